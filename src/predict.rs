//! `semgrid predict`: a contract-v1 model over a folder of layers files, one uint8 class grid
//! per file under the same relative name (what `semgrid eval` pairs with the ground truth).

use crate::eval::array_files;
use crate::io::{read_layers_f32, write_npy_u8};
use anyhow::{anyhow, bail, Context, Result};
use gridcore::{GridLayers, CELLS, COLS, ROWS};
use gridinfer::{Segmenter, SegmenterOptions};
use indicatif::ProgressBar;
use std::path::{Path, PathBuf};

/// What a prediction run did.
#[derive(Debug)]
pub struct PredictSummary {
    /// Files predicted in this run.
    pub predicted: usize,
    /// Files whose prediction already existed (a resumed run).
    pub skipped: usize,
    /// Seconds spent predicting.
    pub seconds: f64,
}

/// The output path of the layers file `rel` (relative to the layers folder): the same relative
/// path under `out`, as `.npy`.
pub fn prediction_path(out: &Path, rel: &Path) -> PathBuf {
    out.join(rel).with_extension("npy")
}

/// Predicts every layers file (`.npy` / `.npz`, shape (5, 501, 1001)) under `layers` into
/// `out`; files whose prediction exists are skipped, so a rerun resumes. `progress` is set up
/// for the number of files to predict.
pub fn predict_dir(
    model: &Path,
    layers: &Path,
    out: &Path,
    options: SegmenterOptions,
    progress: &dyn Fn(u64) -> ProgressBar,
) -> Result<PredictSummary> {
    if !layers.is_dir() {
        bail!("{}: not a folder of layers files", layers.display());
    }
    let files = array_files(layers)?;
    if files.is_empty() {
        bail!("{}: no .npy or .npz layers files", layers.display());
    }
    let todo: Vec<&PathBuf> = files
        .iter()
        .filter(|f| !prediction_path(out, f).exists())
        .collect();
    let skipped = files.len() - todo.len();
    let start = std::time::Instant::now();
    if !todo.is_empty() {
        let mut seg = Segmenter::try_new(model, options).map_err(|e| anyhow!("{e}"))?;
        let mut grid = vec![0u8; CELLS];
        let pb = progress(todo.len() as u64);
        for rel in &todo {
            let path = layers.join(rel);
            let values = read_layers_f32(&path)?;
            let view = GridLayers::new(&values).map_err(|e| anyhow!("{}: {e}", path.display()))?;
            seg.segment(&view, &mut grid)
                .map_err(|e| anyhow!("{}: {e}", path.display()))?;
            write_npy_u8(
                &prediction_path(out, rel),
                &[ROWS as u64, COLS as u64],
                &grid,
            )
            .with_context(|| format!("prediction of {}", path.display()))?;
            pb.inc(1);
        }
        pb.finish_and_clear();
    }
    Ok(PredictSummary {
        predicted: todo.len(),
        skipped,
        seconds: start.elapsed().as_secs_f64(),
    })
}
