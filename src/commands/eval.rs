//! `semgrid eval`.

use anyhow::Result;
use clap::Args;
use std::path::{Path, PathBuf};

/// Evaluate predicted semantic grids against ground truth: per-class IoU and mIoU.
///
/// Predictions are uint8 (501, 1001) .npy files with the same relative paths as the ground
/// truth under --gt. Classes: 0 vehicle, 1 person, 2 two-wheel, 3 rider, 4 road, 5 sidewalk,
/// 6 other-ground, 7 building, 8 object, 9 vegetation, 10 trunk, 11 terrain; 255 unlabeled
/// (ground-truth cells with 255 are skipped). With --observed-from, cells whose layers show
/// observability 0 and no detection are skipped too (Dense Eval).
#[derive(Args)]
pub struct EvalArgs {
    /// Directory of predictions.
    #[arg(long)]
    pred: PathBuf,
    /// Directory of ground truth.
    #[arg(long)]
    gt: PathBuf,
    /// Directory of the layers .npy files (same relative paths) for Dense Eval.
    #[arg(long)]
    observed_from: Option<PathBuf>,
    /// Write the table as CSV here.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Write the results as JSON here: {"miou", "iou": {class: ..}, "confusion": [[..]], ..}.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write the confusion matrix as a PNG here.
    #[arg(long)]
    png: Option<PathBuf>,
}

impl EvalArgs {
    /// Evaluates and writes the reports asked for.
    pub fn run(self) -> Result<()> {
        let observed = self.observed_from.as_deref();
        let (m, scans) = semgrid::eval::evaluate(&self.pred, &self.gt, observed)?;
        let kind = if observed.is_some() {
            "Dense"
        } else {
            "Sparse"
        };
        print!("{}", semgrid::report::iou_table(&m, kind, scans));
        let write_text = |p: &Path, text: String| {
            semgrid::io::write_atomic(p, |w| Ok(std::io::Write::write_all(w, text.as_bytes())?))
        };
        if let Some(p) = &self.csv {
            write_text(p, semgrid::report::iou_csv(&m))?;
            println!("CSV: {}", p.display());
        }
        if let Some(p) = &self.json {
            let report = semgrid::report::IouReport::new(&m, &kind.to_lowercase(), scans);
            write_text(p, serde_json::to_string_pretty(&report)?)?;
            println!("JSON: {}", p.display());
        }
        if let Some(p) = &self.png {
            semgrid::render::write_confusion_png(
                p,
                &m,
                &format!("{kind} Eval confusion matrix, {scans} scans"),
            )?;
            println!("PNG: {}", p.display());
        }
        Ok(())
    }
}
