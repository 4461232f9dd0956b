//! gridinfer: semantic grids from gridcore's layers with a contract-v1 or v2 model (an ONNX file,
//! DeepLabV3 as the training package exports it) in ONNX Runtime.
//!
//! ```no_run
//! use gridinfer::{Segmenter, SegmenterOptions};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut seg = Segmenter::try_new("models/demo-m3l-ido.onnx".as_ref(), SegmenterOptions::default())?;
//! # let layers_buf = vec![0.0f32; gridcore::LAYERS_LEN];
//! # let layers = gridcore::GridLayers::new(&layers_buf)?;
//! let mut classes = vec![0u8; gridcore::CELLS];
//! seg.segment(&layers, &mut classes)?; // one class id per cell, row-major 501 x 1001
//! # Ok(())
//! # }
//! ```
//!
//! ONNX Runtime is loaded at run time from `ORT_DYLIB_PATH` or a path the options name; this
//! crate fetches nothing unless asked ([`runtime`], feature `fetch`), and its one warning (a GPU
//! provider falling back to the CPU) goes through the `log` facade.
//!
//! Minimum supported Rust version: 1.88.

// The kernel macro first: the segmenter uses it too.
#[macro_use]
mod kernels;
pub mod contract;
mod providers;
pub mod runtime;
mod segmenter;

pub use contract::{Contract, Normalisation};
pub use kernels::{argmax, softmax};
pub use providers::Provider;
pub use segmenter::{Segmenter, SegmenterOptions};

/// What went wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// ONNX Runtime could not be found, fetched or loaded, or is too old.
    #[error("ONNX Runtime: {0}")]
    Runtime(String),
    /// The model file cannot be read as an ONNX model.
    #[error("model: {0}")]
    Model(String),
    /// The model breaks the model contract.
    #[error("model contract: {0}")]
    Contract(String),
    /// An execution provider was asked for that this build or machine does not have.
    #[error("execution provider {0}")]
    Provider(String),
    /// A caller's buffer is too short.
    #[error("{0}")]
    Buffer(String),
    /// An error from ONNX Runtime.
    #[error(transparent)]
    Ort(#[from] ort::Error),
}

/// Installs a `log` logger that prints warnings (such as a GPU provider falling back to the
/// CPU) on stderr as `TARGET: warning: MESSAGE`, for programs without a logger of their own;
/// does nothing where a logger is installed already. gridinfer never calls it itself: the
/// `semgrid` CLI and the C ABI's segmenter do.
pub fn log_warnings_to_stderr() {
    struct Stderr;
    impl log::Log for Stderr {
        fn enabled(&self, m: &log::Metadata<'_>) -> bool {
            m.level() <= log::Level::Warn
        }
        fn log(&self, r: &log::Record<'_>) {
            if self.enabled(r.metadata()) {
                eprintln!("{}: warning: {}", r.target(), r.args());
            }
        }
        fn flush(&self) {}
    }
    static LOGGER: Stderr = Stderr;
    if log::set_logger(&LOGGER).is_ok() {
        log::set_max_level(log::LevelFilter::Warn);
    }
}
