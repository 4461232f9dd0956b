//! Inference in Rust (gridinfer, `semgrid predict`) against the training package's `predict`
//! (onnxruntime in Python) on the same layers and model, and the contract's refusals.
//!
//! Needs ONNX Runtime (fetched from PyPI into semgrid's cache on first use, see
//! `semgrid::runtime`) and, for the parity test, the training environment (`bash
//! train/setup.sh`): where that is missing the test prints a notice naming the setup command,
//! and under `CI=true` it fails instead.
#![cfg(feature = "infer")]

#[path = "common/process.rs"]
mod process;

use gridcore::{GridLayers, CELLS, CLASSES};
use gridinfer::{Error, Segmenter, SegmenterOptions};
use process::run;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Segmenter options with the ONNX Runtime the CLI uses.
fn options() -> SegmenterOptions {
    semgrid::runtime::segmenter_options().unwrap()
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn fixture_model() -> PathBuf {
    root().join("models/fixture-m3l-ido.onnx")
}

fn training_env() -> bool {
    let ok = Command::new("bash")
        .arg(root().join("train/setup.sh"))
        .arg("--check")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        let msg = "the training environment does not exist: run `bash train/setup.sh` to compare \
                   gridinfer with the training package's predict";
        assert!(std::env::var("CI").as_deref() != Ok("true"), "{msg}");
        let _ = writeln!(std::io::stderr(), "NOTICE: {msg}");
    }
    ok
}

/// The layers of two simulated scans, written by `semgrid dataset`.
fn layers_dir(t: &Path) -> PathBuf {
    let semgrid = env!("CARGO_BIN_EXE_semgrid");
    let sim = t.join("sim");
    run(
        Command::new(semgrid)
            .args(["simulate", "--scans", "2", "--seed", "41", "--out"])
            .arg(&sim),
        "simulate",
    );
    let ds = t.join("ds");
    run(
        Command::new(semgrid)
            .arg("dataset")
            .arg(&sim)
            .arg("-o")
            .arg(&ds),
        "dataset",
    );
    ds.join("sequences/00/layers")
}

fn read_npy<T: npyz::Deserialize>(path: &Path) -> (Vec<u64>, Vec<T>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec::<T>().unwrap())
}

#[test]
fn predictions_and_logits_equal_the_training_packages() {
    if !training_env() {
        return;
    }
    // Both contract versions of the fixture, each against the training package on the same file.
    for model in [
        fixture_model(),
        root().join("models/fixture-m3l-ido-v2.onnx"),
        root().join("models/demo-m3l-ido.onnx"),
    ] {
        predictions_and_logits_equal_the_training_packages_with(&model);
    }
}

fn predictions_and_logits_equal_the_training_packages_with(model: &Path) {
    let t = tempfile::tempdir().unwrap();
    let layers = layers_dir(t.path());
    let (rust, py) = (t.path().join("pred-rust"), t.path().join("pred-py"));
    run(
        Command::new(env!("CARGO_BIN_EXE_semgrid"))
            .arg("predict")
            .arg(model)
            .arg(&layers)
            .arg("-o")
            .arg(&rust)
            .args(["--threads", "2"]),
        "semgrid predict",
    );
    run(
        Command::new(root().join("train/python"))
            .args(["-m", "semgrid_train", "predict"])
            .arg(model)
            .arg(&layers)
            .arg("-o")
            .arg(&py),
        "python -m semgrid_train predict",
    );
    // The Python side's logits of the first scan, for the 1e-4 comparison.
    let first = layers.join("000000.npy");
    let py_logits = t.path().join("logits.npy");
    run(
        Command::new(root().join("train/python"))
            .arg("-c")
            .arg(
                "import sys, numpy as np\n\
                 from semgrid_train.predict import open_model, logits\n\
                 s, c = open_model(sys.argv[1])\n\
                 x = np.load(sys.argv[2])[None]\n\
                 np.save(sys.argv[3], logits(s, c, x)[0].astype(np.float32))\n",
            )
            .arg(model)
            .arg(&first)
            .arg(&py_logits),
        "python logits",
    );
    for k in 0..2 {
        let name = format!("{k:06}.npy");
        let (shape, a) = read_npy::<u8>(&rust.join(&name));
        let (_, b) = read_npy::<u8>(&py.join(&name));
        assert_eq!(shape, [501, 1001]);
        let same = a.iter().zip(&b).filter(|(x, y)| x == y).count();
        assert!(
            same as f64 >= 0.999 * CELLS as f64,
            "scan {k}: only {same} of {CELLS} cells agree with the training package's predict"
        );
        eprintln!("scan {k}: {same} of {CELLS} cells agree");
    }
    let (shape, want) = read_npy::<f32>(&py_logits);
    assert_eq!(shape, [12, 501, 1001]);
    let (_, values) = read_npy::<f32>(&first);
    let view = GridLayers::new(&values).unwrap();
    let mut seg = Segmenter::try_new(model, options()).unwrap();
    let mut got = vec![0f32; CLASSES * CELLS];
    seg.logits(&view, &mut got).unwrap();
    let worst = got
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    eprintln!("largest logit difference: {worst:e}");
    assert!(worst <= 1e-4, "logits differ by up to {worst}");
}

#[test]
fn predict_resumes_and_names_outputs_like_its_inputs() {
    let t = tempfile::tempdir().unwrap();
    let layers = layers_dir(t.path());
    let out = t.path().join("pred");
    let semgrid = env!("CARGO_BIN_EXE_semgrid");
    let args = |c: &mut Command| {
        c.arg("predict")
            .arg(fixture_model())
            .arg(&layers)
            .arg("-o")
            .arg(&out)
            .args(["--provider", "cpu"]);
    };
    let mut c = Command::new(semgrid);
    args(&mut c);
    let first = run(&mut c, "predict");
    assert!(first.contains("predicted 2 grids"), "{first}");
    std::fs::remove_file(out.join("000001.npy")).unwrap();
    let mut c = Command::new(semgrid);
    args(&mut c);
    let second = run(&mut c, "predict again");
    assert!(
        second.contains("predicted 1 grids") && second.contains("1 already done"),
        "{second}"
    );
    // A GPU provider this build lacks is an error naming it, not a silent CPU run.
    let o = Command::new(semgrid)
        .arg("predict")
        .arg(fixture_model())
        .arg(&layers)
        .arg("-o")
        .arg(t.path().join("x"))
        .args(["--provider", "cuda"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("cuda"), "{err}");
}

#[test]
fn batched_predict_with_probabilities_equals_one_scan_at_a_time() {
    let t = tempfile::tempdir().unwrap();
    let layers = layers_dir(t.path());
    let semgrid = env!("CARGO_BIN_EXE_semgrid");
    let predict = |out: &Path, extra: &[&str]| {
        run(
            Command::new(semgrid)
                .arg("predict")
                .arg(root().join("models/demo-m3l-ido.onnx"))
                .arg(&layers)
                .arg("-o")
                .arg(out)
                .args(["--provider", "cpu", "--threads", "2"])
                .args(extra),
            "predict",
        )
    };
    let (one, two, probs) = (
        t.path().join("one"),
        t.path().join("two"),
        t.path().join("p"),
    );
    predict(&one, &[]);
    let p = probs.to_str().unwrap();
    predict(&two, &["--batch", "2", "--probabilities", p]);
    for k in 0..2 {
        let name = format!("{k:06}.npy");
        let (_, a) = read_npy::<u8>(&one.join(&name));
        let (_, b) = read_npy::<u8>(&two.join(&name));
        let same = a.iter().zip(&b).filter(|(x, y)| x == y).count();
        assert!(
            same as f64 >= 0.9999 * CELLS as f64,
            "scan {k}: batched and single runs agree in {same} of {CELLS} cells"
        );
        let (shape, p) = read_npy::<f32>(&probs.join(&name));
        assert_eq!(shape, [12, 501, 1001]);
        let mut agree = 0;
        for cell in 0..CELLS {
            let col: Vec<f32> = (0..CLASSES).map(|c| p[c * CELLS + cell]).collect();
            let sum: f32 = col.iter().sum();
            assert!((sum - 1.0).abs() < 1e-5, "scan {k} cell {cell}: sum {sum}");
            let best = (0..CLASSES).fold(0, |b, c| if col[c] > col[b] { c } else { b });
            agree += usize::from(best == usize::from(b[cell]));
        }
        // The argmax of the probabilities is the class, but where two logits are within an
        // f32 rounding of each other after the softmax.
        assert!(agree as f64 >= 0.9999 * CELLS as f64, "scan {k}: {agree}");
    }
    // Resuming with --probabilities redoes the scans whose probabilities are missing.
    std::fs::remove_file(probs.join("000001.npy")).unwrap();
    let again = predict(&two, &["--probabilities", p]);
    assert!(again.contains("predicted 1 grids"), "{again}");
    assert!(probs.join("000001.npy").exists());
}

#[test]
fn a_missing_or_foreign_onnx_runtime_is_an_error_naming_it() {
    let t = tempfile::tempdir().unwrap();
    let layers = t.path().join("layers");
    std::fs::create_dir_all(&layers).unwrap();
    semgrid::io::write_npy_f32(
        &layers.join("000000.npy"),
        &[5, 501, 1001],
        &vec![f32::NAN; gridcore::LAYERS_LEN],
    )
    .unwrap();
    // A shared library that is not ONNX Runtime: zlib, on every Debian machine.
    let foreign = [
        "/lib/x86_64-linux-gnu/libz.so.1",
        "/usr/lib/x86_64-linux-gnu/libz.so.1",
    ]
    .into_iter()
    .map(PathBuf::from)
    .find(|p| p.exists());
    let missing = t.path().join("libonnxruntime.so.0.0.0");
    let mut cases = vec![(missing.clone(), "no such file".to_string())];
    if let Some(f) = foreign {
        cases.push((f, "not an ONNX Runtime library".to_string()));
    }
    for (lib, want) in cases {
        let o = Command::new(env!("CARGO_BIN_EXE_semgrid"))
            .arg("predict")
            .arg(fixture_model())
            .arg(&layers)
            .arg("-o")
            .arg(t.path().join("pred"))
            .env("ORT_DYLIB_PATH", &lib)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{}: accepted", lib.display());
        assert!(
            err.contains(&want)
                && err.contains(&lib.display().to_string())
                && !err.contains("panicked"),
            "{}: {err}",
            lib.display()
        );
    }
}

/// Contract version 2 feeds the layers as they are and takes the class ids from the graph: the
/// committed fixture and demo model in both versions (`fixture-m3l-ido-v2.onnx` and
/// `demo-m3l-ido.onnx` are the v1 files that `semgrid_train upgrade` wrapped) give the same
/// class ids, logits and probabilities, bit for bit, one scan at a time and in a batch.
#[test]
fn contract_v1_and_v2_of_one_model_give_the_same_bits() {
    for (v1, v2) in [
        ("fixture-m3l-ido.onnx", "fixture-m3l-ido-v2.onnx"),
        ("demo-m3l-ido-v1.onnx", "demo-m3l-ido.onnx"),
    ] {
        v1_and_v2_give_the_same_bits(
            &root().join("models").join(v1),
            &root().join("models").join(v2),
        );
    }
}

fn v1_and_v2_give_the_same_bits(v1: &Path, v2: &Path) {
    let mut a = Segmenter::try_new(v1, options()).unwrap();
    let mut b = Segmenter::try_new(v2, options()).unwrap();
    assert_eq!((a.contract().version, b.contract().version), (1, 2));
    assert_eq!(a.contract().normalisation, b.contract().normalisation);
    let cfg = semgrid::simulate::SimConfig::default();
    let scans: Vec<Vec<f32>> = [0, 7]
        .iter()
        .map(|&k| {
            let (bin, _) = semgrid::simulate::generate_scan(&cfg, k);
            let points = gridcore::StridedPoints::from_kitti_bytes(&bin).unwrap();
            let mut m =
                semgrid::mapper::Mapper::new(gridcore::Mode::Exact, Default::default()).unwrap();
            m.compute(&points).unwrap();
            m.layers().as_slice().to_vec()
        })
        .collect();
    let views: Vec<GridLayers<'_>> = scans.iter().map(|v| GridLayers::new(v).unwrap()).collect();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for batch in [&views[..1], &views[..]] {
        let n = batch.len();
        let (mut ca, mut cb) = (vec![0u8; n * CELLS], vec![1u8; n * CELLS]);
        let (mut pa, mut pb) = (
            vec![0f32; n * CLASSES * CELLS],
            vec![1f32; n * CLASSES * CELLS],
        );
        a.segment_batch(batch, &mut ca, Some(&mut pa)).unwrap();
        b.segment_batch(batch, &mut cb, Some(&mut pb)).unwrap();
        assert!(ca == cb, "classes, batch of {n}");
        assert!(bits(&pa) == bits(&pb), "probabilities, batch of {n}");
        b.segment_batch(batch, &mut cb, None).unwrap();
        assert!(ca == cb, "classes without probabilities, batch of {n}");
    }
    let (mut la, mut lb) = (vec![0f32; CLASSES * CELLS], vec![1f32; CLASSES * CELLS]);
    a.logits(&views[1], &mut la).unwrap();
    b.logits(&views[1], &mut lb).unwrap();
    assert!(bits(&la) == bits(&lb), "logits");
}

/// The contract-breaking fixtures of `models/contract/` (made by
/// `train/python -m semgrid_train.fixtures`, see models/README.md), each with the part of the
/// message that must name what is wrong.
const BROKEN: [(&str, &str); 12] = [
    ("wrong-input-name.onnx", "the input is named \"layers\""),
    ("wrong-output-name.onnx", "the output is named \"scores\""),
    ("wrong-channel-count.onnx", "[N, 5, 501, 1001]"),
    ("wrong-output-shape.onnx", "[N, 12, 501, 1001]"),
    ("missing-contract-key.onnx", "semgrid.contract is missing"),
    (
        "contract-version-2.onnx",
        "the input is named \"grid\"; the contract names it \"layers\"",
    ),
    (
        "malformed-normalisation.onnx",
        "semgrid.normalisation: not JSON",
    ),
    ("unknown-layer.onnx", "\"elevation\", which is no layer"),
    ("wrong-classes.onnx", "semgrid.classes"),
    (
        "v2-classes-not-uint8.onnx",
        "the output classes is not uint8",
    ),
    (
        "v2-missing-classes.onnx",
        "contract version 2 has two, classes and logits",
    ),
    ("v2-three-channel-input.onnx", "[N, 5, 501, 1001]"),
];

#[test]
fn files_that_break_the_contract_are_refused_naming_what_is_wrong() {
    let dir = root().join("models/contract");
    for (file, want) in BROKEN {
        let path = dir.join(file);
        assert!(path.is_file(), "{} is missing", path.display());
        match Segmenter::try_new(&path, options()) {
            Err(Error::Contract(msg)) => {
                assert!(msg.contains(want), "{file}: {msg:?} does not say {want:?}")
            }
            Err(e) => panic!("{file}: refused with another error: {e}"),
            Ok(_) => panic!("{file}: accepted"),
        }
    }
    let missing = Segmenter::try_new(&dir.join("no-such.onnx"), options());
    assert!(matches!(missing, Err(Error::Model(m)) if m.contains("no such file")));
    let not_onnx = t_file(b"not a model");
    assert!(matches!(
        Segmenter::try_new(not_onnx.path(), options()),
        Err(Error::Model(_))
    ));
}

fn t_file(bytes: &[u8]) -> tempfile::NamedTempFile {
    let mut f = tempfile::Builder::new().suffix(".onnx").tempfile().unwrap();
    f.write_all(bytes).unwrap();
    f
}

#[test]
fn the_inference_benchmarks_print_their_figures_last() {
    let semgrid = env!("CARGO_BIN_EXE_semgrid");
    let last = |args: &[&str]| -> String {
        let text = run(Command::new(semgrid).args(args), &args.join(" "));
        text.lines().last().unwrap_or("").to_string()
    };
    let model = fixture_model();
    let m = model.to_str().unwrap();
    let line = last(&["bench", "infer", m, "--reps", "2", "--threads", "1"]);
    assert!(
        line.starts_with("infer provider=cpu model=fixture-m3l-ido median_ms=")
            && ["min_ms=", "max_ms=", "overhead_pct="]
                .iter()
                .all(|k| line.contains(k)),
        "{line}"
    );
    let t = tempfile::tempdir().unwrap();
    run(
        Command::new(semgrid)
            .args(["simulate", "--scans", "1", "--out"])
            .arg(t.path()),
        "simulate",
    );
    let scan = t.path().join("sequences/00/velodyne/000000.bin");
    // Both versions of the fixture side by side: one line each, in the order given.
    let v2 = root().join("models/fixture-m3l-ido-v2.onnx");
    let args = [
        "bench",
        "pipeline",
        scan.to_str().unwrap(),
        v2.to_str().unwrap(),
        m,
        "--reps",
        "2",
    ];
    let text = run(Command::new(semgrid).args(args), "bench pipeline");
    let lines: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("pipeline "))
        .collect();
    assert!(
        lines.len() == 2
            && lines[0].starts_with("pipeline model=fixture-m3l-ido-v2 provider=cpu")
            && lines[0].contains("normalise_ms=0.000")
            && lines[0].contains("argmax_ms=0.000"),
        "{text}"
    );
    let line = lines[1];
    let keys = [
        "points=",
        "layers_ms=",
        "normalise_ms=",
        "run_ms=",
        "argmax_ms=",
        "total_ms=",
    ];
    assert!(
        line.starts_with("pipeline model=fixture-m3l-ido provider=cpu")
            && keys.iter().all(|k| line.contains(k)),
        "{line}"
    );
}
