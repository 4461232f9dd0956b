//! End-to-end tests of the `semgrid` command line.

#[path = "common/labels.rs"]
mod labels;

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
    // Seed 3: a street with parking lanes and lane markings (not every seed has them).
    let a = simulate(&t.path().join("a"), 3, 3);
    let b = simulate(&t.path().join("b"), 3, 3);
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
    m.compute(&gridcore::StridedPoints::from_kitti_bytes(&bytes).unwrap())
        .unwrap();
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
    let plane = 501 * 1001;
    for mode in ["exact", "polar"] {
        let (a, b) = (t.path().join("a.npy"), t.path().join("b.npy"));
        ok(&["layers", s(&scan), "-o", s(&a), "--mode", mode]);
        ok(&[
            "layers",
            s(&scan),
            "-o",
            s(&b),
            "--height-offset",
            "1.73",
            "--mode",
            mode,
        ]);
        let (_, a) = read_npy_f32(&a);
        let (_, b) = read_npy_f32(&b);
        // Intensity (0) and observability (3): bit for bit the same.
        for layer in [0, 3] {
            let r = layer * plane..(layer + 1) * plane;
            assert!(
                a[r.clone()]
                    .iter()
                    .zip(&b[r])
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "{mode}: layer {layer} changed with the height offset"
            );
        }
        // Heights (1, 2, 4): empty in the same cells, 1.73 m higher elsewhere.
        for layer in [1, 2, 4] {
            let mut n = 0;
            for i in layer * plane..(layer + 1) * plane {
                assert_eq!(
                    a[i].is_nan(),
                    b[i].is_nan(),
                    "{mode}: layer {layer} cell {i}"
                );
                if a[i].is_finite() {
                    assert!(
                        (b[i] - a[i] - 1.73).abs() < 1e-5,
                        "{mode}: layer {layer} cell {i}: {} vs {}",
                        a[i],
                        b[i]
                    );
                    n += 1;
                }
            }
            assert!(n > 1000, "{mode}: layer {layer} has only {n} cells");
        }
    }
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
    let seq = simulate(&t.path().join("sim"), 3, 4);
    let scan = seq.join("velodyne/000000.bin");
    // The three timing figures of a last line, all positive.
    let figures = |last: &str, words: &[&str]| {
        assert_eq!(words.len(), 3, "{last}");
        for (w, key) in words.iter().zip(["median_ms=", "min_ms=", "max_ms="]) {
            let v: f64 = w
                .strip_prefix(key)
                .unwrap_or_else(|| panic!("{last}"))
                .parse()
                .unwrap();
            assert!(v > 0.0, "{last}");
        }
    };
    for mode in ["exact", "polar"] {
        for threads in ["1", "2"] {
            let out = ok(&[
                "bench",
                "layers",
                s(&scan),
                "--mode",
                mode,
                "--reps",
                "3",
                "--threads",
                threads,
            ]);
            assert!(out.contains(&format!("threads: {threads} (")), "{out}");
            let last = out.trim().lines().last().unwrap();
            let words: Vec<&str> = last.split(' ').collect();
            assert_eq!(words[0], "layers");
            assert_eq!(words[1], format!("mode={mode}"));
            assert!(
                words[2].starts_with("points=")
                    && words[2][7..].parse::<usize>().unwrap() > 100_000
            );
            figures(last, &words[3..]);
        }
    }
    // Several scans in turn: the sum and the mean of their points (16 bytes per record).
    let scans: Vec<_> = (0..3)
        .map(|k| seq.join(format!("velodyne/{k:06}.bin")))
        .collect();
    let total: u64 = scans
        .iter()
        .map(|p| std::fs::metadata(p).unwrap().len() / 16)
        .sum();
    let mut args = vec!["bench", "layers", "--reps", "2", "--threads", "2"];
    args.extend(scans.iter().map(|p| s(p)));
    let out = ok(&args);
    assert!(
        out.contains(&format!("scans: 3 in turn, {total} points")),
        "{out}"
    );
    let last = out.trim().lines().last().unwrap();
    let words: Vec<&str> = last.split(' ').collect();
    assert_eq!(words[2], format!("points={}", (total + 1) / 3), "{last}");
    figures(last, &words[3..]);
    // --speedup: one-thread times beside the two-thread ones, and each pair's ratio, which the
    // two lines' extremes bound.
    let out = ok(&[
        "bench",
        "layers",
        s(&scan),
        "--mode",
        "polar",
        "--reps",
        "4",
        "--threads",
        "2",
        "--speedup",
    ]);
    let lines: Vec<&str> = out.trim().lines().collect();
    let value = |line: &str, key: &str| -> f64 {
        let w = line
            .split(' ')
            .find_map(|w| w.strip_prefix(key))
            .unwrap_or_else(|| panic!("no {key} in {line}"));
        w.parse().unwrap_or_else(|_| panic!("{line}"))
    };
    let [.., one, speedup, last] = lines[..] else {
        panic!("{out}")
    };
    assert!(
        one.starts_with("one thread, in the same repetitions: "),
        "{out}"
    );
    assert!(speedup.starts_with("speedup per repetition (one thread's time over 2 threads'): "));
    assert!(speedup.ends_with(" repetitions=4"), "{speedup}");
    figures(last, &last.split(' ').collect::<Vec<_>>()[3..]);
    let quartiles: Vec<f64> = speedup
        .split(' ')
        .find_map(|w| w.strip_prefix("quartiles="))
        .unwrap_or_else(|| panic!("{speedup}"))
        .split('-')
        .map(|q| q.parse().unwrap_or_else(|_| panic!("{speedup}")))
        .collect();
    let [q1, q3] = quartiles[..] else {
        panic!("{speedup}")
    };
    let (lo, median, hi) = (
        value(speedup, "min="),
        value(speedup, "median="),
        value(speedup, "max="),
    );
    assert!(
        0.0 < lo && lo <= q1 && q1 <= median && median <= q3 && q3 <= hi,
        "{speedup}"
    );
    // Every figure is printed to 3 decimals: each may be off by half of the last one.
    let r = 0.0005;
    assert!(
        hi - r <= (value(one, "max_ms=") + r) / (value(last, "min_ms=") - r),
        "{out}"
    );
    assert!(
        lo + r >= (value(one, "min_ms=") - r) / (value(last, "max_ms=") + r),
        "{out}"
    );
    // It needs more than one thread to compare with.
    let o = semgrid(&["bench", "layers", s(&scan), "--speedup"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("--threads 2 or more"),
        "{err}"
    );
    // Out of 1-16: refused by the argument parser, naming the range.
    let o = semgrid(&["bench", "layers", s(&scan), "--threads", "17"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("1..=16"), "{err}");
    let out = ok(&["bench", "floor", s(&scan), "--reps", "3"]);
    let last = out.trim().lines().last().unwrap();
    let words: Vec<&str> = last.split(' ').collect();
    assert!(
        words[0] == "floor" && words[1].starts_with("points="),
        "{last}"
    );
    figures(last, &words[2..]);
    let acc = ok(&["bench", "accuracy", s(&scan)]);
    assert!(acc.contains("obs_l1="), "{acc}");
}

#[test]
fn demo_writes_layers_and_pngs() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("demo");
    let msg = ok(&["demo", "--out", s(&out), "--scans", "2", "--mode", "polar"]);
    assert!(msg.contains("png"), "{msg}");
    let seq = out.join("dataset/sequences/00");
    for k in ["000000", "000001"] {
        let (shape, _) = read_npy_f32(&seq.join(format!("layers/{k}.npy")));
        assert_eq!(shape, vec![5, 501, 1001]);
        for png in ["min_observed_height", "sparse_gt", "dense_gt"] {
            assert!(
                seq.join(format!("png/{k}_{png}.png")).exists(),
                "{k}_{png}.png"
            );
        }
    }
    // It ends with the demo model's prediction of each scan, drawn above the ground truth,
    // and both evaluation tables.
    #[cfg(feature = "infer")]
    {
        for k in ["000000", "000001"] {
            let p = out.join(format!("pred/sequences/00/{k}.npy"));
            assert_eq!(read_grid(&p).len(), 501 * 1001);
            let png = image::open(out.join(format!("png/00_{k}.png"))).unwrap();
            // Three panels of 501 rows under their captions, one title.
            assert!(png.height() > 3 * 501 && png.width() > 1001);
        }
        assert!(
            msg.contains("Sparse Eval: 2 scans") && msg.contains("Dense Eval: 2 scans"),
            "{msg}"
        );
    }
}

fn read_grid(path: &Path) -> Vec<u8> {
    let bytes = std::fs::read(path).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    assert_eq!(npy.shape(), &[501, 1001]);
    npy.into_vec::<u8>().unwrap()
}

fn write_grid(path: &Path, grid: &[u8]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    semgrid::io::write_npy_u8(path, &[501, 1001], grid).unwrap();
}

/// A simulated root and its dataset (layers, sparse and dense ground truth), made once.
fn dataset_fixture() -> &'static (tempfile::TempDir, PathBuf, PathBuf) {
    static F: std::sync::OnceLock<(tempfile::TempDir, PathBuf, PathBuf)> =
        std::sync::OnceLock::new();
    F.get_or_init(|| {
        let t = tempfile::tempdir().unwrap();
        let root = t.path().join("root");
        simulate(&root, 6, 21);
        let out = t.path().join("data");
        let msg = ok(&["dataset", s(&root), "-o", s(&out), "--dense", "--jobs", "2"]);
        assert!(msg.contains("Label distribution over 6 scans"), "{msg}");
        assert!(msg.contains("aggregated 6 to 6 scans"), "{msg}");
        (t, root, out)
    })
}

#[test]
fn dataset_writes_every_output_and_a_manifest() {
    let (_, _, out) = dataset_fixture();
    let seq = out.join("sequences/00");
    for k in 0..6 {
        let (shape, _) = read_npy_f32(&seq.join(format!("layers/{k:06}.npy")));
        assert_eq!(shape, vec![5, 501, 1001]);
        let sparse = read_grid(&seq.join(format!("sparse_gt/{k:06}.npy")));
        let dense = read_grid(&seq.join(format!("dense_gt/{k:06}.npy")));
        let labelled = |g: &[u8]| g.iter().filter(|&&c| c != 255).count();
        assert!(labelled(&dense) > labelled(&sparse));
        assert!(sparse.iter().chain(&dense).all(|&c| c < 12 || c == 255));
    }
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["scans"].as_array().unwrap().len(), 6);
    assert_eq!(manifest["settings"]["dense"], true);
    assert_eq!(manifest["scans"][0]["aggregated_scans"], 6);
}

/// The one `.npy` inside an `.npz`, as bytes; fails unless the archive holds exactly
/// `arr_0.npy`.
fn npz_member(path: &Path) -> Vec<u8> {
    let mut zip = zip::ZipArchive::new(std::fs::File::open(path).unwrap()).unwrap();
    assert_eq!(zip.len(), 1, "{}", path.display());
    let mut entry = zip.by_index(0).unwrap();
    assert_eq!(entry.name().unwrap(), "arr_0.npy");
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut entry, &mut bytes).unwrap();
    bytes
}

#[test]
fn compressed_dataset_holds_the_same_arrays_and_eval_reads_it() {
    let (t, root, plain) = dataset_fixture();
    let packed = t.path().join("packed");
    ok(&[
        "dataset",
        s(root),
        "-o",
        s(&packed),
        "--dense",
        "--jobs",
        "2",
        "--compress",
    ]);
    let (a, b) = (plain.join("sequences/00"), packed.join("sequences/00"));
    for what in ["layers", "sparse_gt", "dense_gt"] {
        for k in 0..6 {
            let npy = a.join(format!("{what}/{k:06}.npy"));
            let npz = b.join(format!("{what}/{k:06}.npz"));
            assert!(!b.join(format!("{what}/{k:06}.npy")).exists());
            assert_eq!(npz_member(&npz), std::fs::read(&npy).unwrap(), "{what} {k}");
            let (zs, ns) = (
                std::fs::metadata(&npz).unwrap().len(),
                std::fs::metadata(&npy).unwrap().len(),
            );
            assert!(zs * 3 < ns, "{what} {k}: {zs} vs {ns} bytes");
        }
    }
    // .npy predictions against .npz ground truth, Dense Eval through .npz layers.
    let report = ok(&[
        "eval",
        "--pred",
        s(&a.join("dense_gt")),
        "--gt",
        s(&b.join("dense_gt")),
        "--observed-from",
        s(&b.join("layers")),
    ]);
    assert!(report.contains("mIoU 1.000 over"), "{report}");
    // Rerunning into a dataset made without --compress is refused (other settings).
    let err = fails(&["dataset", s(root), "-o", s(plain), "--dense", "--compress"]);
    assert!(err.contains("other settings"), "{err}");
}

#[test]
fn eval_of_ground_truth_against_itself_and_a_shifted_copy() {
    let (t, _, out) = dataset_fixture();
    let gt = out.join("sequences/00/sparse_gt");
    let json = t.path().join("self.json");
    let msg = ok(&["eval", "--pred", s(&gt), "--gt", s(&gt), "--json", s(&json)]);
    assert!(msg.contains("Sparse Eval: 6 scans"), "{msg}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(r["miou"], 1.0);
    for (name, v) in r["iou"].as_object().unwrap() {
        assert!(v.is_null() || v == 1.0, "{name}: {v}");
    }

    // Predictions shifted one column to the right (x + 0.1 m); the expected IoUs come from a
    // confusion matrix counted here.
    let pred = t.path().join("shifted");
    let mut conf = [[0u64; 12]; 12];
    let mut missed = [0u64; 12];
    for k in 0..6 {
        let g = read_grid(&gt.join(format!("{k:06}.npy")));
        let mut p = vec![255u8; g.len()];
        for r in 0..501 {
            for c in 1..1001 {
                p[r * 1001 + c] = g[r * 1001 + c - 1];
            }
        }
        for (&a, &b) in g.iter().zip(&p) {
            if a != 255 {
                if b < 12 {
                    conf[a as usize][b as usize] += 1;
                } else {
                    missed[a as usize] += 1;
                }
            }
        }
        write_grid(&pred.join(format!("{k:06}.npy")), &p);
    }
    let json = t.path().join("shifted.json");
    let csv = t.path().join("shifted.csv");
    let png = t.path().join("confusion.png");
    ok(&[
        "eval",
        "--pred",
        s(&pred),
        "--gt",
        s(&gt),
        "--json",
        s(&json),
        "--csv",
        s(&csv),
        "--png",
        s(&png),
    ]);
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let mut ious = Vec::new();
    for k in 0..12 {
        let tp = conf[k][k];
        let fp: u64 = (0..12).filter(|&g| g != k).map(|g| conf[g][k]).sum();
        let fn_: u64 = (0..12).filter(|&q| q != k).map(|q| conf[k][q]).sum::<u64>() + missed[k];
        let name = gridcore::CLASS_NAMES[k];
        if tp + fp + fn_ == 0 {
            assert!(r["iou"][name].is_null());
        } else {
            let want = tp as f64 / (tp + fp + fn_) as f64;
            assert!(
                (r["iou"][name].as_f64().unwrap() - want).abs() < 1e-12,
                "{name}"
            );
            ious.push(want);
        }
        assert_eq!(
            r["confusion"][k]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap())
                .collect::<Vec<_>>(),
            conf[k].to_vec()
        );
    }
    let miou = ious.iter().sum::<f64>() / ious.len() as f64;
    assert!(miou < 0.95, "a shifted copy scores lower: {miou}");
    assert!((r["miou"].as_f64().unwrap() - miou).abs() < 1e-12);
    let csv = std::fs::read_to_string(&csv).unwrap();
    assert!(csv.starts_with("class,iou,tp,fp,fn\nvehicle,"), "{csv}");
    assert!(image::open(&png).is_ok());

    // Dense Eval skips unobserved cells: never more cells than Sparse Eval on the same grids.
    let dense = out.join("sequences/00/dense_gt");
    let layers = out.join("sequences/00/layers");
    let all = ok(&["eval", "--pred", s(&dense), "--gt", s(&dense)]);
    let observed = ok(&[
        "eval",
        "--pred",
        s(&dense),
        "--gt",
        s(&dense),
        "--observed-from",
        s(&layers),
    ]);
    let cells = |m: &str| -> u64 {
        m.split(" labelled cells")
            .next()
            .unwrap()
            .rsplit(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    assert!(observed.contains("Dense Eval"));
    assert!(cells(&observed) < cells(&all), "{observed}\n{all}");

    // Missing predictions and wrong shapes are named.
    let err = fails(&[
        "eval",
        "--pred",
        s(&t.path().join("nowhere")),
        "--gt",
        s(&gt),
    ]);
    assert!(
        err.contains("6 predictions missing") && err.contains("000000.npy"),
        "{err}"
    );
    let bad = t.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    for k in 0..6 {
        semgrid::io::write_npy_u8(
            &bad.join(format!("{k:06}.npy")),
            &[501, 1000],
            &vec![0u8; 501 * 1000],
        )
        .unwrap();
    }
    let err = fails(&["eval", "--pred", s(&bad), "--gt", s(&gt)]);
    assert!(
        err.contains("shape [501, 1000], expected [501, 1001]"),
        "{err}"
    );
}

#[test]
fn shards_merge_into_the_same_dataset_and_reruns_resume() {
    let (t, root, full) = dataset_fixture();
    let out = t.path().join("sharded");
    let a = ok(&[
        "dataset",
        s(root),
        "-o",
        s(&out),
        "--dense",
        "--shard",
        "1/2",
    ]);
    assert!(a.contains("computed 3 scans"), "{a}");
    let b = ok(&[
        "dataset",
        s(root),
        "-o",
        s(&out),
        "--dense",
        "--shard",
        "2/2",
    ]);
    assert!(
        b.contains("computed 3 scans") && b.contains("over 6 scans"),
        "{b}"
    );
    for k in 0..6 {
        for what in ["sparse_gt", "dense_gt"] {
            let f = format!("sequences/00/{what}/{k:06}.npy");
            assert_eq!(
                std::fs::read(out.join(&f)).unwrap(),
                std::fs::read(full.join(&f)).unwrap(),
                "{f}"
            );
        }
    }
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["scans"].as_array().unwrap().len(), 6);

    // A scan whose stats file is gone (a killed run) is redone, and only that one.
    std::fs::remove_file(out.join("sequences/00/stats/000004.json")).unwrap();
    let c = ok(&[
        "dataset",
        s(root),
        "-o",
        s(&out),
        "--dense",
        "--shard",
        "2/2",
    ]);
    assert!(
        c.contains("computed 1 scans") && c.contains("2 already done"),
        "{c}"
    );
    // Other settings into the same output are refused.
    let err = fails(&[
        "dataset",
        s(root),
        "-o",
        s(&out),
        "--dense",
        "--max-range",
        "20",
    ]);
    assert!(
        err.contains("settings.json") && err.contains("other settings"),
        "{err}"
    );
}

/// Every `.part` file under `dir`, recursively.
fn part_files(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut dirs = vec![dir.to_path_buf()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "part") {
                found.push(p);
            }
        }
    }
    found.sort();
    found
}

/// This machine's name as semgrid's temporary file names carry it (README, "Datasets"): the
/// kernel's host name with every character but `[A-Za-z0-9-]` turned into `-`.
fn host_tag() -> String {
    let raw = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    raw.trim()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .take(64)
        .collect()
}

#[cfg(target_os = "linux")]
#[test]
fn a_killed_dataset_run_leaves_no_temp_files_after_resume_but_a_live_shards_stay() {
    use std::time::{Duration, Instant};
    let (t, root, full) = dataset_fixture();
    let host = host_tag();
    // A process that has exited and been reaped: its pid names no process now.
    let mut gone = Command::new("true").spawn().unwrap();
    gone.wait().unwrap();
    // A live process standing for a shard still writing into the same folder.
    let mut live = Command::new("sleep").arg("60").spawn().unwrap();
    let mut left_by_kills = 0;
    // Kill points: after a fixed time (0 = none), or as soon as the n-th distinct temporary file
    // is seen (a kill in the middle of a write).
    for (delay_ms, nth_part) in [(100u64, 0usize), (1000, 0), (0, 1), (0, 4), (0, 9)] {
        let out = t.path().join(format!("killed-{delay_ms}ms-{nth_part}"));
        let mut child = Command::new(env!("CARGO_BIN_EXE_semgrid"))
            .args(["dataset", s(root), "-o", s(&out), "--dense", "--jobs", "2"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let start = Instant::now();
        let mut seen = std::collections::BTreeSet::new();
        while start.elapsed() < Duration::from_millis(delay_ms)
            || (nth_part > 0 && seen.len() < nth_part && start.elapsed() < Duration::from_secs(60))
        {
            seen.extend(part_files(&out));
            if nth_part == 0 {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        child.kill().unwrap(); // SIGKILL: no destructor runs, temporary files stay
        child.wait().unwrap();
        left_by_kills += part_files(&out).len();
        // Leftovers of a dead run and of a live one, as their names record them.
        let dir = out.join("sequences/00/layers");
        std::fs::create_dir_all(&dir).unwrap();
        let dead = dir.join(format!(".semgrid-{}@{host}.Ab12Cd.part", gone.id()));
        let alive = dir.join(format!(".semgrid-{}@{host}.Ef34Gh.part", live.id()));
        let elsewhere = dir.join(format!(".semgrid-{}@other-host-x.Ij56Kl.part", gone.id()));
        for f in [&dead, &alive, &elsewhere] {
            std::fs::write(f, [0u8; 64]).unwrap();
        }
        let out_text = semgrid(&["dataset", s(root), "-o", s(&out), "--dense", "--jobs", "2"]);
        assert!(
            out_text.status.success(),
            "resume after a kill at {delay_ms} ms / temporary file {nth_part} failed"
        );
        let err = String::from_utf8_lossy(&out_text.stderr);
        assert!(err.contains("temporary file(s) of a killed run"), "{err}");
        let mut kept = vec![alive.clone(), elsewhere.clone()];
        kept.sort();
        assert_eq!(
            part_files(&out),
            kept,
            "after a kill at {delay_ms} ms / temporary file {nth_part}: only the live process's and the other host's temporary files may stay"
        );
        for k in 0..6 {
            for what in ["layers", "sparse_gt", "dense_gt"] {
                let f = format!("sequences/00/{what}/{k:06}.npy");
                assert!(
                    std::fs::read(out.join(&f)).unwrap() == std::fs::read(full.join(&f)).unwrap(),
                    "{f} after a kill at {delay_ms} ms / temporary file {nth_part} differs from an uninterrupted run"
                );
            }
        }
    }
    live.kill().unwrap();
    live.wait().unwrap();
    // Kills during a write left real temporary files behind (how many depends on where each
    // landed), not only the planted ones.
    assert!(left_by_kills > 0, "no kill landed during a write");
    eprintln!("the kills left {left_by_kills} temporary file(s) in all");
}

/// A scan's sparse ground truth counted here from its files: each labelled point's cell by the
/// formula of docs/definitions.md (f64 division), per cell the class maximising weight x count (weight 5 for
/// classes 0-3, else 1; ties to the lower id), 255 where no labelled point falls.
fn encode_reference(scan: &Path, labels: &Path) -> Vec<u8> {
    let pts = std::fs::read(scan).unwrap();
    let labs = std::fs::read(labels).unwrap();
    let f = |b: &[u8], i: usize| f32::from_le_bytes(b[i..i + 4].try_into().unwrap());
    let mut counts: std::collections::HashMap<usize, [u32; 12]> = Default::default();
    for (p, l) in pts.chunks_exact(16).zip(labs.chunks_exact(4)) {
        let (x, y) = (f64::from(f(p, 0)), f64::from(f(p, 4)));
        let class = labels::class_of_raw(u32::from_le_bytes(l.try_into().unwrap()));
        let (col, row) = (((x + 50.05) / 0.1).floor(), ((25.05 - y) / 0.1).floor());
        if class == 255 || !(0.0..1001.0).contains(&col) || !(0.0..501.0).contains(&row) {
            continue;
        }
        counts
            .entry(row as usize * 1001 + col as usize)
            .or_default()[class as usize] += 1;
    }
    let mut grid = vec![255u8; 501 * 1001];
    for (cell, n) in counts {
        grid[cell] = labels::argmax(&n);
    }
    grid
}

#[test]
fn dataset_input_errors_name_the_file_and_the_problem() {
    let t = tempfile::tempdir().unwrap();
    let seq = simulate(&t.path().join("r"), 2, 8);
    let root = t.path().join("r");
    let run = |name: &str| {
        fails(&[
            "dataset",
            s(&root),
            "-o",
            s(&t.path().join(name)),
            "--dense",
        ])
    };

    let label = seq.join("labels/000001.label");
    let good = std::fs::read(&label).unwrap();
    std::fs::write(&label, &good[..good.len() - 8]).unwrap();
    let err = run("o1");
    assert!(
        err.contains("000001.label")
            && err.contains(&format!(
                "{} labels, but the scan has {} points",
                good.len() / 4 - 2,
                good.len() / 4
            )),
        "{err}"
    );
    std::fs::write(&label, &good).unwrap();

    let poses = seq.join("poses.txt");
    let good = std::fs::read_to_string(&poses).unwrap();
    std::fs::write(&poses, good.lines().next().unwrap()).unwrap();
    let err = run("o2");
    assert!(
        err.contains("poses.txt") && err.contains("1 poses, but scans go up to index 1"),
        "{err}"
    );
    std::fs::write(&poses, good.replacen("e+00", "e+0x", 1)).unwrap();
    let err = run("o3");
    assert!(
        err.contains("poses.txt: line 1: value") && err.contains("not a finite number"),
        "{err}"
    );
    std::fs::write(&poses, &good).unwrap();

    let calib = seq.join("calib.txt");
    let good = std::fs::read_to_string(&calib).unwrap();
    std::fs::write(
        &calib,
        good.lines()
            .filter(|l| !l.starts_with("Tr:"))
            .collect::<Vec<_>>()
            .join("\n"),
    )
    .unwrap();
    let err = run("o4");
    assert!(
        err.contains("calib.txt") && err.contains("no 'Tr:' line"),
        "{err}"
    );
    std::fs::write(&calib, &good).unwrap();

    let scan = seq.join("velodyne/000000.bin");
    let labels = seq.join("labels/000000.label");
    let out = t.path().join("enc.npy");
    ok(&["encode", s(&scan), s(&labels), "-o", s(&out)]);
    assert_eq!(read_grid(&out), encode_reference(&scan, &labels));
    let err = fails(&[
        "encode",
        s(&scan),
        s(&seq.join("labels/missing.label")),
        "-o",
        s(&out),
    ]);
    assert!(
        err.contains("missing.label") && err.contains("cannot read"),
        "{err}"
    );
}

/// An error with a cause keeps it: the CLI prints the whole chain, context first, on one line.
/// A corrupt stats file of a done scan is named by the dataset's context, and the JSON
/// parser's own message follows it.
#[test]
fn a_nested_cause_reaches_the_error_message() {
    let t = tempfile::tempdir().unwrap();
    let root = t.path().join("sim");
    simulate(&root, 1, 31);
    let out = t.path().join("ds");
    ok(&["dataset", s(&root), "-o", s(&out)]);
    let stats = out.join("sequences/00/stats/000000.json");
    std::fs::write(&stats, "{ not json").unwrap();
    let err = fails(&["dataset", s(&root), "-o", s(&out)]);
    let context = format!("{}: not a stats file: ", stats.display());
    let at = err
        .find(&context)
        .unwrap_or_else(|| panic!("no context in: {err}"));
    let cause = err[at + context.len()..].trim();
    assert!(
        cause.contains("line 1 column"),
        "the parser's message is not there: {err}"
    );
}
