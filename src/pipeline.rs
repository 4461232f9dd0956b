//! `semgrid run` (and the end of `semgrid demo`): the whole chain on a SemanticKITTI root.
//! Layers and ground truth (`semgrid dataset`), prediction (`semgrid predict`), a PNG per scan
//! of the prediction above the sparse and dense ground truth, and the Sparse and Dense Eval.

use crate::dataset::DatasetOptions;
use crate::io::read_grid_u8;
use crate::kitti::Sequence;
use crate::predict::{predict_dir, PredictOptions};
use crate::progress::Progress;
use anyhow::Result;
use gridcore::ConfusionMatrix;
use gridinfer::SegmenterOptions;
use std::path::{Path, PathBuf};

/// What the chain produced.
pub struct PipelineSummary {
    /// Where the dataset (layers, ground truth) went: `OUT/dataset`.
    pub dataset: PathBuf,
    /// Where the predictions went: `OUT/pred/sequences/SS/NNNNNN.npy`.
    pub predictions: PathBuf,
    /// The PNGs written: `OUT/png/SS_NNNNNN.png`.
    pub pngs: Vec<PathBuf>,
    /// Sparse Eval over the labelled scans: matrix and scan count (None without labels).
    pub sparse: Option<(ConfusionMatrix, usize)>,
    /// Dense Eval over the scans with dense ground truth (None without poses).
    pub dense: Option<(ConfusionMatrix, usize)>,
}

/// Runs the chain: `dataset` says where and how to compute the layers and ground truth (its
/// `out` is replaced by `out/dataset`; dense ground truth where every sequence has poses), then
/// `model` predicts every scan.
pub fn run(
    model: &Path,
    mut dataset: DatasetOptions,
    out: &Path,
    options: SegmenterOptions,
    progress: &dyn Progress,
) -> Result<PipelineSummary> {
    let names = match &dataset.sequences {
        Some(v) => v.clone(),
        None => Sequence::list(&dataset.root)?,
    };
    let seqs: Vec<Sequence> = names
        .iter()
        .map(|n| Sequence::open(&dataset.root, n, false))
        .collect::<Result<_>>()?;
    dataset.dense = seqs.iter().all(|s| s.poses.is_some());
    dataset.sequences = Some(names.clone());
    dataset.out = out.join("dataset");
    crate::dataset::run(&dataset, progress)?;
    let pred_root = out.join("pred");
    let mut summary = PipelineSummary {
        dataset: dataset.out.clone(),
        predictions: pred_root.clone(),
        pngs: Vec::new(),
        sparse: None,
        dense: None,
    };
    for seq in &seqs {
        let dir = dataset.out.join("sequences").join(&seq.name);
        let pred = pred_root.join("sequences").join(&seq.name);
        predict_dir(
            model,
            &dir.join("layers"),
            &pred,
            options.clone(),
            &PredictOptions::default(),
            progress,
        )?;
        for (slot, gt, observed) in [
            (&mut summary.sparse, dir.join("sparse_gt"), None),
            (
                &mut summary.dense,
                dir.join("dense_gt"),
                Some(dir.join("layers")),
            ),
        ] {
            if !gt.is_dir() || crate::eval::array_files(&gt)?.is_empty() {
                continue;
            }
            let (m, n) = crate::eval::evaluate(&pred, &gt, observed.as_deref())?;
            match slot {
                Some((total, scans)) => {
                    total.merge(&m);
                    *scans += n;
                }
                None => *slot = Some((m, n)),
            }
        }
        for scan in &seq.scans {
            let stem = format!("{:06}", scan.index);
            let p = read_grid_u8(&pred.join(format!("{stem}.npy")))?;
            let mut panels: Vec<(String, Vec<u8>)> =
                vec![(format!("prediction ({})", model_name(model)), p)];
            for (what, sub) in [
                ("sparse ground truth", "sparse_gt"),
                ("dense ground truth", "dense_gt"),
            ] {
                if let Some(f) =
                    crate::io::find_array(&dir.join(sub), Path::new(&format!("{stem}.npy")))
                {
                    panels.push((what.to_string(), read_grid_u8(&f)?));
                }
            }
            let png = out.join("png").join(format!("{}_{stem}.png", seq.name));
            let views: Vec<(&str, &[u8])> = panels
                .iter()
                .map(|(c, g)| (c.as_str(), g.as_slice()))
                .collect();
            crate::render::write_semantic_panels(
                &png,
                &views,
                &format!("sequence {} scan {stem}", seq.name),
            )?;
            summary.pngs.push(png);
        }
    }
    Ok(summary)
}

/// The model's file name without `.onnx`.
pub fn model_name(model: &Path) -> String {
    model.file_stem().map_or_else(
        || model.display().to_string(),
        |s| s.to_string_lossy().into_owned(),
    )
}
