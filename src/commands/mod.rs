//! One module per subcommand: each an `Args` struct (its options, as `--help` shows them) with
//! `run(self)`, which parses nothing itself and leaves the work to the `semgrid` library. The
//! arguments several commands share are here.

pub mod bench;
pub mod dataset;
pub mod demo;
pub mod encode;
pub mod eval;
pub mod layers;
#[cfg(feature = "infer")]
pub mod predict;
#[cfg(feature = "infer")]
pub mod run;
pub mod simulate;

use anyhow::{Context, Result};
use clap::Args;
use gridcore::{MapperConfig, Mode, StridedPoints};
use std::path::Path;
#[cfg(feature = "infer")]
use std::path::PathBuf;

/// How a grid map is computed.
#[derive(Args, Clone, Copy)]
pub struct MapArgs {
    /// exact: per-ray cartesian traversal (the reference); polar: polar accumulation remapped
    /// through a lookup table (the paper's method, faster, approximate dense layers).
    #[arg(long, default_value = "exact")]
    pub mode: ModeArg,
    /// Added to every height [m]; e.g. 1.73 for heights above the ground on the KITTI car.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, value_parser = finite_metres)]
    pub height_offset: f32,
}

impl MapArgs {
    /// The mapper's settings.
    pub fn config(&self) -> MapperConfig {
        MapperConfig::default().with_height_offset(self.height_offset)
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.mode.into()
    }
}

/// A finite number of metres (the height offset).
fn finite_metres(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if !v.is_finite() {
        return Err("must be a finite number of metres".into());
    }
    Ok(v)
}

/// `--mode`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum ModeArg {
    // No doc comments: clap would list them in --help (the option's own help names both).
    Exact,
    Polar,
}

impl From<ModeArg> for Mode {
    fn from(m: ModeArg) -> Mode {
        match m {
            ModeArg::Exact => Mode::Exact,
            ModeArg::Polar => Mode::Polar,
        }
    }
}

/// Where a model runs.
#[cfg(feature = "infer")]
#[derive(Args, Clone)]
pub struct ProviderArgs {
    /// Execution provider: cpu, cuda, tensorrt (builds with the `cuda` / `tensorrt` features and
    /// an ONNX Runtime with them, via ORT_DYLIB_PATH), or auto (the best available; a GPU
    /// provider that cannot be used falls back to the CPU with a warning).
    #[arg(long, default_value = "auto")]
    provider: String,
    /// Make a fallback from the GPU provider to the CPU an error.
    #[arg(long)]
    require_gpu: bool,
    /// GPU device id.
    #[arg(long, default_value_t = 0)]
    device: i32,
    /// ONNX Runtime intra-op threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Where TensorRT keeps the engines it builds, so that later runs start fast (tensorrt
    /// provider only).
    #[arg(long, value_name = "DIR")]
    tensorrt_cache: Option<PathBuf>,
}

#[cfg(feature = "infer")]
impl ProviderArgs {
    /// The segmenter's options; ONNX Runtime is found (or fetched, once) by the CLI first.
    pub fn options(&self) -> Result<gridinfer::SegmenterOptions> {
        let provider: gridinfer::Provider = self.provider.parse()?;
        let options = semgrid::runtime::segmenter_options()?
            .with_provider(provider)
            .with_intra_threads(self.threads)
            .with_device_id(self.device)
            .with_require_gpu(self.require_gpu);
        Ok(match &self.tensorrt_cache {
            Some(dir) => options.with_tensorrt_cache(dir),
            None => options,
        })
    }
}

/// The points of a KITTI `.bin` scan read from `path`.
pub fn kitti_points<'a>(bytes: &'a [u8], path: &Path) -> Result<StridedPoints<'a>> {
    StridedPoints::from_kitti_bytes(bytes)
        .with_context(|| format!("{}: not a KITTI .bin scan", path.display()))
}
