//! Evaluation of predicted semantic grids against ground truth: the confusion matrix summed
//! over all scans, per-class IoU and mIoU (Sparse Eval; Dense Eval when the layers say what each
//! scan observed).

use crate::io::{find_array, read_grid_u8, read_layers_f32, ArrayFormat};
use anyhow::{bail, Context, Result};
use gridcore::{ConfusionMatrix, GridLayers};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// The array files (`.npy` and `.npz`) under `dir`, as paths relative to it, sorted.
pub fn array_files(dir: &Path) -> Result<Vec<PathBuf>> {
    fn walk(base: &Path, dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
        for e in
            std::fs::read_dir(dir).with_context(|| format!("{}: cannot list", dir.display()))?
        {
            let path = e
                .with_context(|| format!("{}: cannot list", dir.display()))?
                .path();
            if path.is_dir() {
                walk(base, &path, out)?;
            } else if ArrayFormat::of(&path).is_some() {
                out.push(path.strip_prefix(base).unwrap_or(&path).to_path_buf());
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out)?;
    out.sort();
    Ok(out)
}

/// Evaluates every ground-truth file under `gt` against the file of the same relative path
/// under `pred`; with `observed_from`, skips cells each scan did not observe (layers file of
/// the same relative path). Paths match without their extension: a `.npy` prediction serves a
/// `.npz` ground truth and the other way round. Returns the matrix and the number of scans.
pub fn evaluate(
    pred: &Path,
    gt: &Path,
    observed_from: Option<&Path>,
) -> Result<(ConfusionMatrix, usize)> {
    let files = array_files(gt)?;
    if files.is_empty() {
        bail!("{}: no ground-truth .npy files", gt.display());
    }
    // Each ground truth with its prediction, looked up once.
    let pairs: Vec<(&PathBuf, Option<PathBuf>)> =
        files.iter().map(|f| (f, find_array(pred, f))).collect();
    let missing: Vec<String> = pairs
        .iter()
        .filter(|(_, p)| p.is_none())
        .map(|(f, _)| pred.join(f).with_extension("npy").display().to_string())
        .collect();
    if !missing.is_empty() {
        let more = if missing.len() > 3 {
            format!(" and {} more", missing.len() - 3)
        } else {
            String::new()
        };
        bail!(
            "{} predictions missing: {}{more}",
            missing.len(),
            missing[..missing.len().min(3)].join(", ")
        );
    }
    let matrices: Vec<ConfusionMatrix> = pairs
        .par_iter()
        .filter_map(|(f, pf)| pf.as_ref().map(|pf| (*f, pf)))
        .map(|(f, pf)| -> Result<ConfusionMatrix> {
            let g = read_grid_u8(&gt.join(f))?;
            let p = read_grid_u8(pf)?;
            let mut m = ConfusionMatrix::new();
            match observed_from {
                Some(dir) => {
                    let lp = find_array(dir, f).with_context(|| {
                        format!(
                            "{}: layers file missing (.npy or .npz)",
                            dir.join(f).with_extension("npy").display()
                        )
                    })?;
                    let l = read_layers_f32(&lp)?;
                    let layers = GridLayers::new(&l).with_context(|| lp.display().to_string())?;
                    m.add_observed(&g, &p, &layers)
                }
                None => m.add(&g, &p),
            }
            .with_context(|| f.display().to_string())?;
            Ok(m)
        })
        .collect::<Result<_>>()?;
    let mut total = ConfusionMatrix::new();
    for m in &matrices {
        total.merge(m);
    }
    Ok((total, files.len()))
}
