//! `semgrid predict`: a contract-v1 or v2 model over a folder of layers files, one uint8 class grid
//! per file under the same relative name (what `semgrid eval` pairs with the ground truth).

use crate::eval::array_files;
use crate::io::{read_layers_f32, write_npy_f32, write_npy_u8};
use crate::progress::Progress;
use anyhow::{bail, Context, Result};
use gridcore::{GridLayers, CELLS, CLASSES, COLS, ROWS};
use gridinfer::{Segmenter, SegmenterOptions};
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

/// What to write besides the class grids, and how many scans go through the model at once.
#[derive(Clone, Debug)]
pub struct PredictOptions {
    /// Scans per run of the model (at least 1).
    pub batch: usize,
    /// Where to write each scan's per-class probabilities, (12, 501, 1001) float32 `.npy`
    /// under the same relative name (none: not written).
    pub probabilities: Option<PathBuf>,
}

impl Default for PredictOptions {
    fn default() -> Self {
        Self {
            batch: 1,
            probabilities: None,
        }
    }
}

/// Predicts every layers file (`.npy` / `.npz`, shape (5, 501, 1001)) under `layers` into
/// `out`; files whose outputs exist are skipped, so a rerun resumes. Each output is written
/// whole or not at all; a bad layers file stops the run with an error naming it, after the
/// batches before it were written. `progress` hears of every file predicted (stage "grids").
pub fn predict_dir(
    model: &Path,
    layers: &Path,
    out: &Path,
    options: SegmenterOptions,
    predict: &PredictOptions,
    progress: &dyn Progress,
) -> Result<PredictSummary> {
    if !layers.is_dir() {
        bail!("{}: not a folder of layers files", layers.display());
    }
    if predict.batch == 0 {
        bail!("a batch holds at least one scan");
    }
    let files = array_files(layers)?;
    if files.is_empty() {
        bail!("{}: no .npy or .npz layers files", layers.display());
    }
    let done = |rel: &PathBuf| {
        prediction_path(out, rel).exists()
            && predict
                .probabilities
                .as_ref()
                .is_none_or(|p| prediction_path(p, rel).exists())
    };
    let todo: Vec<&PathBuf> = files.iter().filter(|f| !done(f)).collect();
    let skipped = files.len() - todo.len();
    let start = std::time::Instant::now();
    if !todo.is_empty() {
        let mut seg = Segmenter::try_new(model, options)
            .with_context(|| format!("model {}", model.display()))?;
        progress.start("grids", todo.len() as u64);
        let done = predict_files(&todo, layers, out, predict, &mut seg, progress);
        progress.finish();
        done?;
    }
    Ok(PredictSummary {
        predicted: todo.len(),
        skipped,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Predicts `todo` (relative names under `layers`) in batches into `out`.
fn predict_files(
    todo: &[&PathBuf],
    layers: &Path,
    out: &Path,
    predict: &PredictOptions,
    seg: &mut Segmenter,
    progress: &dyn Progress,
) -> Result<()> {
    let batch = predict.batch.min(todo.len());
    let mut grids = vec![0u8; batch * CELLS];
    let mut probs = match predict.probabilities {
        Some(_) => vec![0f32; batch * CLASSES * CELLS],
        None => Vec::new(),
    };
    for chunk in todo.chunks(batch) {
        let values = chunk
            .iter()
            .map(|rel| read_layers_f32(&layers.join(rel)))
            .collect::<Result<Vec<_>>>()?;
        let views = values
            .iter()
            .zip(chunk)
            .map(|(v, rel)| {
                GridLayers::new(v).with_context(|| layers.join(rel).display().to_string())
            })
            .collect::<Result<Vec<_>>>()?;
        let names = || {
            chunk
                .iter()
                .map(|rel| layers.join(rel).display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let p = predict.probabilities.as_ref().map(|_| &mut probs[..]);
        seg.segment_batch(&views, &mut grids, p)
            .with_context(names)?;
        for (i, rel) in chunk.iter().enumerate() {
            let path = layers.join(rel);
            write_npy_u8(
                &prediction_path(out, rel),
                &[ROWS as u64, COLS as u64],
                &grids[i * CELLS..][..CELLS],
            )
            .with_context(|| format!("prediction of {}", path.display()))?;
            if let Some(dir) = &predict.probabilities {
                write_npy_f32(
                    &prediction_path(dir, rel),
                    &[CLASSES as u64, ROWS as u64, COLS as u64],
                    &probs[i * CLASSES * CELLS..][..CLASSES * CELLS],
                )
                .with_context(|| format!("probabilities of {}", path.display()))?;
            }
            progress.step();
        }
    }
    Ok(())
}
