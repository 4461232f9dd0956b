//! GPU providers on a machine whose ONNX Runtime has none (the CPU-only wheel this project
//! fetches): a request for CUDA or TensorRT falls back to the CPU with a warning, or fails with
//! `require_gpu`. Built with the `cuda` feature (`cargo test -p gridinfer --features cuda`);
//! CI runs it so.
#![cfg(feature = "cuda")]

use gridinfer::{Error, Provider, Segmenter, SegmenterOptions};

fn model() -> &'static std::path::Path {
    concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/fixture-m3l-ido.onnx"
    )
    .as_ref()
}

#[test]
fn cuda_without_a_gpu_runtime_falls_back_to_the_cpu_or_fails_when_required() {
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
        let seg =
            Segmenter::try_new(model(), SegmenterOptions::default().with_provider(p)).unwrap();
        assert_eq!(seg.provider(), Provider::Cpu, "{p:?} falls back to the CPU");
    }
    let strict = Segmenter::try_new(
        model(),
        SegmenterOptions::default()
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
