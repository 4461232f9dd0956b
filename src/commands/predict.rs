//! `semgrid predict`.

use super::ProviderArgs;
use anyhow::Result;
use clap::Args;
use semgrid::predict::PredictOptions;
use semgrid::progress::Bars;
use std::path::PathBuf;

/// Predict semantic grids with a model (ONNX, contract version 1 or 2): one uint8 (501, 1001)
/// .npy of class ids per layers file, under the same relative name in -o (what `semgrid eval
/// --pred` reads). Files already predicted are skipped, so a rerun resumes.
///
/// ONNX Runtime 1.31 is loaded from ORT_DYLIB_PATH, else from semgrid's cache
/// (SEMGRID_ORT_CACHE, default ~/.cache/semgrid/onnxruntime/1.31.1), where the first run
/// fetches the onnxruntime wheel from PyPI with pip (said on screen).
#[derive(Args)]
pub struct PredictArgs {
    /// The model (e.g. models/demo-m3l-ido.onnx).
    model: PathBuf,
    /// Folder of layers files, (5, 501, 1001) float32 .npy or .npz, searched recursively
    /// (e.g. a dataset's sequences/08/layers).
    layers: PathBuf,
    /// Output folder.
    #[arg(short, long)]
    out: PathBuf,
    #[command(flatten)]
    gpu: ProviderArgs,
    /// Scans per run of the model (1-64). A GPU may gain from larger batches; on the CPU they
    /// were not faster in our measurements.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
    batch: u64,
    /// Also write each scan's per-class probabilities (softmax of the logits) into this
    /// folder: (12, 501, 1001) float32 .npy, class after class, same relative names (24 MB
    /// per scan).
    #[arg(long, value_name = "DIR")]
    probabilities: Option<PathBuf>,
}

impl PredictArgs {
    /// Predicts every layers file.
    pub fn run(self) -> Result<()> {
        let predict = PredictOptions {
            batch: self.batch as usize,
            probabilities: self.probabilities,
        };
        let s = semgrid::predict::predict_dir(
            &self.model,
            &self.layers,
            &self.out,
            self.gpu.options()?,
            &predict,
            &Bars::new(),
        )?;
        println!(
            "predicted {} grids in {:.1} s, {} already done; output in {}",
            s.predicted,
            s.seconds,
            s.skipped,
            self.out.display()
        );
        Ok(())
    }
}
