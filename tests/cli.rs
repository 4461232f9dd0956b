//! End-to-end tests of the `semgrid` command line.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn semgrid(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_semgrid"))
        .args(args)
        .output()
        .expect("run semgrid")
}

fn ok(args: &[&str]) -> String {
    let out = semgrid(args);
    assert!(
        out.status.success(),
        "semgrid {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn fails(args: &[&str]) -> String {
    let out = semgrid(args);
    assert!(!out.status.success(), "semgrid {args:?} should fail");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        err.trim().lines().count(),
        1,
        "error should be one line: {err}"
    );
    err
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Reads a float32 .npy written by semgrid: (shape, values).
fn read_npy_f32(path: &Path) -> (Vec<u64>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec::<f32>().unwrap())
}

fn simulate(dir: &Path, scans: usize, seed: u64) -> PathBuf {
    ok(&[
        "simulate",
        "--out",
        s(dir),
        "--scans",
        &scans.to_string(),
        "--seed",
        &seed.to_string(),
    ]);
    dir.join("sequences/00")
}

#[test]
fn simulate_writes_a_semantickitti_sequence_deterministically() {
    let t = tempfile::tempdir().unwrap();
    let a = simulate(&t.path().join("a"), 3, 5);
    let b = simulate(&t.path().join("b"), 3, 5);
    let c = simulate(&t.path().join("c"), 3, 6);
    for f in [
        "velodyne/000002.bin",
        "labels/000002.label",
        "poses.txt",
        "calib.txt",
        "times.txt",
    ] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f} differs for one seed"
        );
    }
    assert_ne!(
        std::fs::read(a.join("velodyne/000000.bin")).unwrap(),
        std::fs::read(c.join("velodyne/000000.bin")).unwrap()
    );

    let bin = std::fs::read(a.join("velodyne/000000.bin")).unwrap();
    let lab = std::fs::read(a.join("labels/000000.label")).unwrap();
    assert_eq!(bin.len() % 16, 0);
    assert_eq!(bin.len() / 16, lab.len() / 4, "one label per point");
    let n = bin.len() / 16;
    assert!(
        (100_000..140_000).contains(&n),
        "HDL-64E-like point count, got {n}"
    );
    let labels: Vec<u32> = lab
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let sem: std::collections::BTreeSet<u32> = labels.iter().map(|l| l & 0xffff).collect();
    for needed in [10, 40, 44, 48, 50, 51, 60, 70, 71, 72, 80, 252] {
        assert!(sem.contains(&needed), "class {needed} missing from {sem:?}");
    }
    // Moving things carry instance ids; stuff does not.
    assert!(labels
        .iter()
        .filter(|l| *l & 0xffff == 252)
        .all(|l| l >> 16 != 0));
    assert!(labels
        .iter()
        .filter(|l| *l & 0xffff == 40)
        .all(|l| l >> 16 == 0));

    let poses = std::fs::read_to_string(a.join("poses.txt")).unwrap();
    assert_eq!(poses.lines().count(), 3);
    assert!(poses.lines().all(|l| l.split_whitespace().count() == 12));
    let calib = std::fs::read_to_string(a.join("calib.txt")).unwrap();
    assert!(calib.lines().any(|l| l.starts_with("Tr: ")));
    assert_eq!(
        std::fs::read_to_string(a.join("times.txt"))
            .unwrap()
            .lines()
            .count(),
        3
    );
}

#[test]
fn layers_writes_the_npy_the_library_computes() {
    let t = tempfile::tempdir().unwrap();
    let seq = simulate(&t.path().join("sim"), 1, 2);
    let scan = seq.join("velodyne/000000.bin");
    let out = t.path().join("l.npy");
    let png = t.path().join("png");
    let msg = ok(&["layers", s(&scan), "-o", s(&out), "--png", s(&png)]);
    assert!(msg.contains("used"), "{msg}");
    let (shape, data) = read_npy_f32(&out);
    assert_eq!(shape, vec![5, 501, 1001]);

    let bytes = std::fs::read(&scan).unwrap();
    let mut m = semgrid::mapper::Mapper::new(gridcore::Mode::Exact, Default::default()).unwrap();
    m.compute(&gridcore::StridedPoints::from_kitti_bytes(&bytes).unwrap());
    assert!(data
        .iter()
        .zip(m.layers().as_slice())
        .all(|(a, b)| a.to_bits() == b.to_bits()));
    for layer in gridcore::Layer::ALL {
        let p = png.join(format!("000000_{}.png", layer.name()));
        let img = image::open(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(img.width() > 1001 && img.height() > 501);
    }
    // No temporary files left behind.
    assert!(std::fs::read_dir(t.path()).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .ends_with(".part")));
}

#[test]
fn height_offset_shifts_heights_only() {
    let t = tempfile::tempdir().unwrap();
    let seq = simulate(&t.path().join("sim"), 1, 3);
    let scan = seq.join("velodyne/000000.bin");
    let (a, b) = (t.path().join("a.npy"), t.path().join("b.npy"));
    ok(&["layers", s(&scan), "-o", s(&a)]);
    ok(&[
        "layers",
        s(&scan),
        "-o",
        s(&b),
        "--height-offset",
        "1.73",
        "--mode",
        "polar",
    ]);
    let (_, a) = read_npy_f32(&a);
    let (_, b) = read_npy_f32(&b);
    let plane = 501 * 1001;
    let lo = plane..2 * plane;
    let mut n = 0;
    for i in lo {
        if a[i].is_finite() {
            assert!((b[i] - a[i] - 1.73).abs() < 1e-5);
            n += 1;
        }
    }
    assert!(n > 1000);
}

#[test]
fn empty_scan_gives_valid_empty_layers() {
    let t = tempfile::tempdir().unwrap();
    let scan = t.path().join("empty.bin");
    std::fs::write(&scan, []).unwrap();
    let out = t.path().join("e.npy");
    ok(&["layers", s(&scan), "-o", s(&out), "--mode", "polar"]);
    let (shape, data) = read_npy_f32(&out);
    assert_eq!(shape, vec![5, 501, 1001]);
    let plane = 501 * 1001;
    assert!(data[..3 * plane].iter().all(|v| v.is_nan()));
    assert!(data[3 * plane..4 * plane].iter().all(|&v| v == 0.0));
    assert!(data[4 * plane..].iter().all(|v| v.is_nan()));
}

#[test]
fn bad_input_gives_a_one_line_error_naming_the_file() {
    let t = tempfile::tempdir().unwrap();
    let bad = t.path().join("bad.bin");
    std::fs::write(&bad, [0u8; 33]).unwrap();
    let out = t.path().join("x.npy");
    let err = fails(&["layers", s(&bad), "-o", s(&out)]);
    assert!(
        err.contains("bad.bin") && err.contains("multiple of 16"),
        "{err}"
    );
    assert!(!out.exists());

    let missing = t.path().join("missing.bin");
    let err = fails(&["layers", s(&missing), "-o", s(&out)]);
    assert!(
        err.contains("missing.bin") && err.contains("cannot read"),
        "{err}"
    );

    // An output directory that cannot be created (a file is in the way): nothing written.
    let good = t.path().join("good.bin");
    std::fs::write(&good, [0u8; 32]).unwrap();
    let blocker = t.path().join("blocker");
    std::fs::write(&blocker, b"x").unwrap();
    let target = blocker.join("sub/out.npy");
    let err = fails(&["layers", s(&good), "-o", s(&target)]);
    assert!(err.contains("blocker"), "{err}");

    let err = fails(&["simulate", "--out", s(&blocker.join("sim")), "--scans", "1"]);
    assert!(err.contains("blocker"), "{err}");
}

#[test]
fn bench_prints_its_figure_last() {
    let t = tempfile::tempdir().unwrap();
    let seq = simulate(&t.path().join("sim"), 1, 4);
    let scan = seq.join("velodyne/000000.bin");
    for mode in ["exact", "polar"] {
        let out = ok(&["bench", "layers", s(&scan), "--mode", mode, "--reps", "3"]);
        let last = out.trim().lines().last().unwrap();
        let words: Vec<&str> = last.split(' ').collect();
        assert_eq!(words[0], "layers");
        assert_eq!(words[1], format!("mode={mode}"));
        assert!(
            words[2].starts_with("points=") && words[2][7..].parse::<usize>().unwrap() > 100_000
        );
        for (w, key) in words[3..].iter().zip(["median_ms=", "min_ms=", "max_ms="]) {
            let v: f64 = w
                .strip_prefix(key)
                .unwrap_or_else(|| panic!("{last}"))
                .parse()
                .unwrap();
            assert!(v > 0.0);
        }
    }
    let acc = ok(&["bench", "accuracy", s(&scan)]);
    assert!(acc.contains("obs_l1="), "{acc}");
}

#[test]
fn demo_writes_layers_and_pngs() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("demo");
    let msg = ok(&["demo", "--out", s(&out), "--scans", "2", "--mode", "polar"]);
    assert!(msg.contains("png"), "{msg}");
    for k in ["000000", "000001"] {
        let (shape, _) = read_npy_f32(&out.join(format!("layers/{k}.npy")));
        assert_eq!(shape, vec![5, 501, 1001]);
        assert!(out
            .join(format!("png/{k}_min_observed_height.png"))
            .exists());
    }
}
