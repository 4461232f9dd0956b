//! Execution providers: which one a segmenter asked for, and registering a GPU one on the
//! session builder, or falling back to the CPU.

use crate::{Error, SegmenterOptions};
use std::path::Path;

/// Where the model runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Provider {
    /// ONNX Runtime's CPU execution provider.
    Cpu,
    /// NVIDIA CUDA (feature `cuda`, and an ONNX Runtime built with it: the `onnxruntime-gpu`
    /// wheel and the CUDA libraries).
    Cuda,
    /// NVIDIA TensorRT (feature `tensorrt`), with CUDA and the CPU behind it.
    TensorRt,
    /// The best this build and this ONNX Runtime offer (TensorRT, CUDA, CPU, in that order).
    Auto,
}

impl Provider {
    /// `cpu`, `cuda`, `tensorrt` or `auto`.
    pub fn name(self) -> &'static str {
        match self {
            Provider::Cpu => "cpu",
            Provider::Cuda => "cuda",
            Provider::TensorRt => "tensorrt",
            Provider::Auto => "auto",
        }
    }
}

impl std::str::FromStr for Provider {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        match s {
            "cpu" => Ok(Provider::Cpu),
            "auto" => Ok(Provider::Auto),
            "cuda" if cfg!(feature = "cuda") => Ok(Provider::Cuda),
            "tensorrt" if cfg!(feature = "tensorrt") => Ok(Provider::TensorRt),
            "cuda" | "tensorrt" => Err(Error::Provider(format!(
                "{s}: this build has no {s} support (build with the `{s}` feature); use cpu or auto"
            ))),
            _ => Err(Error::Provider(format!(
                "{s}: unknown execution provider (cpu, cuda, tensorrt, auto)"
            ))),
        }
    }
}

type Builder = ort::session::builder::SessionBuilder;

/// What registering a GPU provider came to; each gives the builder back.
#[cfg_attr(
    not(any(feature = "cuda", feature = "tensorrt")),
    allow(dead_code) // without a GPU feature nothing registers
)]
enum Registered {
    /// The provider is set up.
    Yes(Builder),
    /// This build or this ONNX Runtime lacks it.
    Missing(Builder),
    /// ONNX Runtime refused it (e.g. CUDA libraries missing), for this reason.
    Failed(String, Builder),
}

/// Registers the GPU provider `p` (Cuda or TensorRt) on `builder`.
#[allow(unused_variables, unused_mut)]
fn register_gpu(p: Provider, options: &SegmenterOptions, builder: Builder) -> Registered {
    #[cfg(any(feature = "cuda", feature = "tensorrt"))]
    use ort::ep::ExecutionProvider;
    match p {
        #[cfg(feature = "cuda")]
        Provider::Cuda => {
            if !ort::ep::CUDA::is_available().unwrap_or(false) {
                return Registered::Missing(builder);
            }
            let ep = ort::ep::CUDA::default()
                .with_device_id(options.device_id)
                .build()
                .error_on_failure();
            match builder.with_execution_providers([ep]) {
                Ok(b) => Registered::Yes(b),
                Err(e) => Registered::Failed(e.to_string(), e.recover()),
            }
        }
        #[cfg(feature = "tensorrt")]
        Provider::TensorRt => {
            if !ort::ep::TensorRT::is_available().unwrap_or(false) {
                return Registered::Missing(builder);
            }
            let mut trt = ort::ep::TensorRT::default().with_device_id(options.device_id);
            if let Some(dir) = &options.tensorrt_cache {
                trt = trt
                    .with_engine_cache(true)
                    .with_engine_cache_path(dir.display().to_string());
            }
            match builder.with_execution_providers([trt.build().error_on_failure()]) {
                Ok(b) => Registered::Yes(b),
                Err(e) => Registered::Failed(e.to_string(), e.recover()),
            }
        }
        _ => Registered::Missing(builder),
    }
}

/// Sets up the provider asked for: a GPU one where this build and ONNX Runtime have it, else
/// the CPU with a warning through the `log` facade (an error with `require_gpu`). Returns the
/// provider in use.
pub(crate) fn choose_provider(
    options: &SegmenterOptions,
    mut builder: Builder,
    library: &Path,
) -> Result<(Builder, Provider), Error> {
    let wanted: &[Provider] = match options.provider {
        Provider::Cpu => &[],
        Provider::Cuda => &[Provider::Cuda],
        Provider::TensorRt => &[Provider::TensorRt],
        Provider::Auto => &[Provider::TensorRt, Provider::Cuda],
    };
    let mut why = Vec::new();
    for &p in wanted {
        let compiled = (p == Provider::Cuda && cfg!(feature = "cuda"))
            || (p == Provider::TensorRt && cfg!(feature = "tensorrt"));
        if !compiled {
            continue;
        }
        match register_gpu(p, options, builder) {
            Registered::Yes(b) => return Ok((b, p)),
            Registered::Missing(b) => {
                why.push(format!(
                    "{}: not in the ONNX Runtime at {} (the CPU-only onnxruntime wheel has no GPU providers; use onnxruntime-gpu through ORT_DYLIB_PATH)",
                    p.name(),
                    library.display()
                ));
                builder = b;
            }
            Registered::Failed(e, b) => {
                why.push(format!("{}: {e}", p.name()));
                builder = b;
            }
        }
    }
    if options.provider != Provider::Cpu && !why.is_empty() {
        let msg = why.join("; ");
        if options.require_gpu {
            return Err(Error::Provider(format!("{msg} (require_gpu is set)")));
        }
        log::warn!(target: "gridinfer", "{msg}; running on the CPU");
    }
    Ok((builder, Provider::Cpu))
}
