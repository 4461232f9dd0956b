//! GPU providers on a machine whose ONNX Runtime has none (the CPU-only wheel this project
//! fetches): a request for CUDA or TensorRT falls back to the CPU with a warning, or fails with
//! `require_gpu`. Built with the `cuda` feature (`cargo test -p gridinfer --features cuda`);
//! CI runs it so.
#![cfg(feature = "cuda")]

mod common;

use gridinfer::{Error, Provider, Segmenter};
use std::sync::Mutex;

/// The warnings gridinfer logs, kept for the test to read.
struct Warnings(Mutex<Vec<String>>);

impl log::Log for Warnings {
    fn enabled(&self, m: &log::Metadata<'_>) -> bool {
        m.level() <= log::Level::Warn
    }
    fn log(&self, r: &log::Record<'_>) {
        if self.enabled(r.metadata()) {
            let line = format!("{}: {}", r.target(), r.args());
            self.0.lock().unwrap().push(line);
        }
    }
    fn flush(&self) {}
}

static WARNINGS: Warnings = Warnings(Mutex::new(Vec::new()));

fn model() -> &'static std::path::Path {
    concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/fixture-m3l-ido.onnx"
    )
    .as_ref()
}

#[test]
fn cuda_without_a_gpu_runtime_falls_back_to_the_cpu_or_fails_when_required() {
    log::set_logger(&WARNINGS).unwrap();
    log::set_max_level(log::LevelFilter::Warn);
    // The first segmenter loads ONNX Runtime.
    Segmenter::try_new(model(), common::options().with_provider(Provider::Cpu)).unwrap();
    let (library, _) = gridinfer::runtime::loaded().unwrap();
    let has_cuda = std::process::Command::new("nm")
        .args(["-D", "--defined-only"])
        .arg(&library)
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains("CUDA"));
    if has_cuda {
        // A GPU build of ONNX Runtime through ORT_DYLIB_PATH: this test is about the CPU one.
        eprintln!(
            "NOTICE: {} has CUDA symbols; fallback test skipped",
            library.display()
        );
        return;
    }
    for p in [Provider::Cuda, Provider::Auto] {
        WARNINGS.0.lock().unwrap().clear();
        let seg = Segmenter::try_new(model(), common::options().with_provider(p)).unwrap();
        assert_eq!(seg.provider(), Provider::Cpu, "{p:?} falls back to the CPU");
        let warned = WARNINGS.0.lock().unwrap().clone();
        assert!(
            warned.iter().any(|w| w.starts_with("gridinfer: ")
                && w.contains("cuda")
                && w.ends_with("running on the CPU")),
            "{p:?}: the fallback is a warning through the log facade: {warned:?}"
        );
    }
    let strict = Segmenter::try_new(
        model(),
        common::options()
            .with_provider(Provider::Cuda)
            .with_require_gpu(true),
    );
    match strict {
        Err(Error::Provider(msg)) => assert!(
            msg.contains("cuda")
                && msg.contains("require_gpu")
                && msg.contains("not in the ONNX Runtime"),
            "{msg}"
        ),
        Err(e) => panic!("another error: {e}"),
        Ok(_) => panic!("require_gpu accepted a CPU fallback"),
    }
}
