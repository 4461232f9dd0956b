//! `semgrid run`.

use super::{MapArgs, ProviderArgs};
use anyhow::Result;
use clap::Args;
use semgrid::dataset::DatasetOptions;
use semgrid::progress::Bars;
use std::path::PathBuf;

/// The whole chain on a SemanticKITTI root: layers and ground truth (as `semgrid dataset`,
/// dense where poses exist), a model's prediction of every scan, one PNG per scan of the
/// prediction above the sparse and dense ground truth, and the Sparse and Dense Eval tables.
///
/// Writes OUT/dataset (as `semgrid dataset`), OUT/pred/sequences/SS/NNNNNN.npy (uint8 class
/// ids) and OUT/png/SS_NNNNNN.png. Reruns resume.
#[derive(Args)]
pub struct RunArgs {
    /// The model (e.g. models/demo-m3l-ido.onnx).
    model: PathBuf,
    /// SemanticKITTI root (sequences/SS/velodyne, labels, poses.txt, calib.txt).
    root: PathBuf,
    /// Output folder.
    #[arg(short, long)]
    out: PathBuf,
    /// Sequences, comma-separated (default: all).
    #[arg(long, value_delimiter = ',')]
    sequences: Option<Vec<String>>,
    #[command(flatten)]
    gpu: ProviderArgs,
    /// Worker threads for the layers and ground truth (default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
    #[command(flatten)]
    map: MapArgs,
}

impl RunArgs {
    /// Runs the chain and prints where everything went and the evaluation.
    pub fn run(self) -> Result<()> {
        let dataset = DatasetOptions::new(&self.root, self.out.join("dataset"))
            .with_sequences(self.sequences)
            .with_dense(true)
            .with_map(self.map.mode(), self.map.height_offset)
            .with_jobs(self.jobs);
        let s = semgrid::pipeline::run(
            &self.model,
            dataset,
            &self.out,
            self.gpu.options()?,
            &Bars::new(),
        )?;
        println!("layers and ground truth: {}", s.dataset.display());
        println!(
            "predictions ({}): {}",
            semgrid::pipeline::model_name(&self.model),
            s.predictions.display()
        );
        if let Some(first) = s.pngs.first() {
            println!(
                "PNGs, prediction above the ground truth: {} ({} files)",
                first.display(),
                s.pngs.len()
            );
        }
        if s.sparse.is_none() && s.dense.is_none() {
            println!(
                "no labels under {}: nothing to evaluate",
                self.root.display()
            );
        }
        print!(
            "{}",
            semgrid::report::eval_tables(s.sparse.as_ref(), s.dense.as_ref())
        );
        Ok(())
    }
}
