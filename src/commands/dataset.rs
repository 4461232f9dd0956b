//! `semgrid dataset`.

use super::MapArgs;
use anyhow::Result;
use clap::Args;
use semgrid::dataset::{DatasetOptions, DatasetSummary};
use semgrid::progress::Bars;
use std::path::PathBuf;

/// Generate a dataset from a SemanticKITTI root: per scan the five layers, the sparse and
/// (with --dense) the dense semantic ground truth as .npy, a manifest, the label distribution.
///
/// Writes OUT/sequences/SS/{layers,sparse_gt,dense_gt,png,stats}/NNNNNN.*: layers float32
/// (5, 501, 1001); ground truth uint8 (501, 1001), 255 = unlabeled, classes as in `semgrid
/// eval`; .npy, or .npz with --compress. Scans already done (their stats file exists) are
/// skipped, so a rerun resumes.
/// OUT/settings.json records the settings; a rerun with other settings is refused.
#[derive(Args)]
pub struct DatasetArgs {
    /// SemanticKITTI root (holding sequences/SS/velodyne, labels, poses.txt, calib.txt).
    root: PathBuf,
    /// Output root.
    #[arg(short, long)]
    out: PathBuf,
    /// Sequences to process, comma-separated (default: all).
    #[arg(long, value_delimiter = ',')]
    sequences: Option<Vec<String>>,
    /// Also write dense ground truth (needs poses.txt and calib.txt).
    #[arg(long)]
    dense: bool,
    /// Maximum range r [m]: dense ground truth aggregates the scans within 2 r.
    #[arg(long, default_value_t = 50.0)]
    max_range: f64,
    /// SemanticKITTI YAML config whose learning_map replaces the built-in label map.
    #[arg(long)]
    label_config: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Also write PNGs: each layer, and the ground truth beside the max detected height.
    #[arg(long)]
    png: bool,
    /// Process shard K of N (e.g. 3/8): a deterministic, contiguous 1/N of all scans, for
    /// cluster array jobs; the shards' manifests merge into OUT/manifest.json.
    #[arg(long, value_parser = parse_shard)]
    shard: Option<(usize, usize)>,
    /// Write the arrays compressed, as .npz (zip, deflate level 1; ~4.5x smaller) instead of
    /// .npy. NumPy reads them as they are (`np.load(f)["arr_0"]`); `semgrid eval`, the
    /// training package and `predict` read either format.
    #[arg(long)]
    compress: bool,
    #[command(flatten)]
    map: MapArgs,
}

impl DatasetArgs {
    /// Generates the dataset and prints what it did.
    pub fn run(self) -> Result<()> {
        let opts = DatasetOptions::new(self.root, self.out)
            .with_sequences(self.sequences)
            .with_dense(self.dense)
            .with_map(self.map.mode(), self.map.height_offset)
            .with_max_range(self.max_range)
            .with_label_config(self.label_config)
            .with_jobs(self.jobs)
            .with_png(self.png)
            .with_shard(self.shard)
            .with_compress(self.compress);
        let summary = semgrid::dataset::run(&opts, &Bars::new())?;
        print_summary(&opts, &summary);
        Ok(())
    }
}

/// What a dataset run did: scans computed and skipped, the label distribution, the dense
/// ground truth's aggregation, the manifest.
pub fn print_summary(opts: &DatasetOptions, s: &DatasetSummary) {
    if !s.removed_temp_files.is_empty() {
        eprintln!(
            "removed {} temporary file(s) of a killed run, e.g. {}",
            s.removed_temp_files.len(),
            s.removed_temp_files[0].display()
        );
    }
    let rate = if s.seconds > 0.0 {
        s.computed as f64 / s.seconds
    } else {
        0.0
    };
    println!(
        "computed {} scans in {:.1} s ({:.2} scans/s), {} already done; output in {}",
        s.computed,
        s.seconds,
        rate,
        s.skipped,
        opts.out.display()
    );
    let (sparse, dense, n) = semgrid::dataset::label_distribution(&s.merged);
    if n > 0 {
        print!(
            "{}",
            semgrid::report::label_distribution_table(&sparse, dense.as_ref(), n)
        );
    }
    let agg = s.merged.aggregated_scans();
    if let (Some(lo), Some(hi)) = (agg.iter().min(), agg.iter().max()) {
        println!(
            "dense ground truth aggregated {lo} to {hi} scans per frame (mean {:.1})",
            agg.iter().sum::<usize>() as f64 / agg.len() as f64
        );
    }
    println!("manifest: {}", opts.out.join("manifest.json").display());
}

/// `--shard K/N`.
fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (k, n) = s.split_once('/').ok_or("expected K/N, e.g. 2/8")?;
    let number = |v: &str| {
        v.trim()
            .parse::<usize>()
            .map_err(|_| format!("'{v}' is not a number"))
    };
    let (k, n) = (number(k)?, number(n)?);
    semgrid::dataset::check_shard(k, n)?;
    Ok((k, n))
}
