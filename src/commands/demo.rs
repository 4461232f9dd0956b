//! `semgrid demo`.

use super::MapArgs;
use anyhow::{bail, Result};
use clap::Args;
use semgrid::dataset::DatasetOptions;
use semgrid::progress::Bars;
use semgrid::simulate::{simulate, SimConfig};
use std::path::PathBuf;

/// Simulate a short sequence and generate its dataset: layers, sparse and dense ground truth,
/// PNGs; then predict every scan with the committed demo model (models/demo-m3l-ido.onnx),
/// draw each prediction above its ground truth and print the Sparse and Dense Eval tables.
#[derive(Args)]
pub struct DemoArgs {
    /// Output directory (the sequence goes to OUT/sim, the dataset to OUT/dataset).
    #[arg(long, default_value = "demo-out")]
    out: PathBuf,
    /// Number of scans to simulate.
    #[arg(long, default_value_t = 5)]
    scans: usize,
    /// Seed of the simulated scene.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    map: MapArgs,
}

impl DemoArgs {
    /// Runs the demo.
    pub fn run(self) -> Result<()> {
        let out = &self.out;
        if self.scans == 0 {
            bail!("--scans must be at least 1");
        }
        let sim_root = out.join("sim");
        let cfg = SimConfig {
            scans: self.scans,
            seed: self.seed,
            ..SimConfig::default()
        };
        let sim = simulate(&sim_root, &cfg, &Bars::new())?;
        println!(
            "simulated {} scans of SemanticKITTI sequence 00 into {}",
            self.scans,
            sim.sequence_dir.display()
        );
        let data = out.join("dataset");
        let options = DatasetOptions::new(sim_root, &data)
            .with_dense(true)
            .with_map(self.map.mode(), self.map.height_offset)
            .with_png(true);
        #[cfg(feature = "infer")]
        let predicted = {
            let model =
                std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/demo-m3l-ido.onnx");
            semgrid::pipeline::run(
                &model,
                options,
                out,
                semgrid::runtime::segmenter_options()?,
                &Bars::new(),
            )?
        };
        #[cfg(not(feature = "infer"))]
        {
            let summary = semgrid::dataset::run(&options, &Bars::new())?;
            super::dataset::print_summary(&options, &summary);
        }
        let png = data.join("sequences/00/png");
        println!(
            "grid maps: {} (float32 (5, 501, 1001) .npy)",
            data.join("sequences/00/layers").display()
        );
        println!(
            "ground truth: {} and {} (uint8 (501, 1001) .npy)",
            data.join("sequences/00/sparse_gt").display(),
            data.join("sequences/00/dense_gt").display()
        );
        println!(
            "PNGs: {} (e.g. {} and {})",
            png.display(),
            png.join("000000_observability.png").display(),
            png.join("000000_dense_gt.png").display()
        );
        #[cfg(feature = "infer")]
        {
            println!(
                "predicted semantic grids (models/demo-m3l-ido.onnx, trained on other simulated cities): {}",
                predicted.predictions.display()
            );
            if let Some(first) = predicted.pngs.first() {
                println!(
                    "prediction above the sparse and dense ground truth: {}",
                    first.display()
                );
            }
            print!(
                "{}",
                semgrid::report::eval_tables(predicted.sparse.as_ref(), predicted.dense.as_ref())
            );
        }
        Ok(())
    }
}
