//! `semgrid encode`.

use super::kitti_points;
use anyhow::Result;
use clap::Args;
use gridcore::{COLS, ROWS};
use semgrid::groundtruth::{GtBuilder, LabelledScan};
use std::path::PathBuf;

/// Encode one labelled scan as its sparse ground truth: uint8 .npy (501, 1001), 255 = unlabeled.
#[derive(Args)]
pub struct EncodeArgs {
    /// The scan (.bin).
    scan: PathBuf,
    /// Its labels (.label).
    labels: PathBuf,
    /// Output .npy file.
    #[arg(short, long)]
    out: PathBuf,
    /// SemanticKITTI YAML config whose learning_map replaces the built-in label map.
    #[arg(long)]
    label_config: Option<PathBuf>,
    /// Also write a PNG of it.
    #[arg(long)]
    png: Option<PathBuf>,
}

impl EncodeArgs {
    /// Encodes and writes the sparse ground truth.
    pub fn run(self) -> Result<()> {
        let (scan, out) = (&self.scan, &self.out);
        let map = semgrid::labelconfig::label_map(self.label_config.as_deref())?;
        let bytes = semgrid::io::read_scan_bytes(scan)?;
        let n = kitti_points(&bytes, scan)?.len();
        let labelled_scan = LabelledScan {
            labels: semgrid::kitti::read_labels(&self.labels, n)?,
            bytes,
        };
        let mut gt = GtBuilder::new(map, 50.0)?;
        let mut grid = vec![0u8; gridcore::CELLS];
        let labelled = gt.sparse(&labelled_scan, &mut grid)?;
        semgrid::io::write_npy_u8(out, &[ROWS as u64, COLS as u64], &grid)?;
        println!(
            "{}: {labelled} labelled cells -> {}",
            scan.display(),
            out.display()
        );
        if let Some(p) = &self.png {
            semgrid::render::write_semantic_png(
                p,
                &grid,
                None,
                &format!("sparse ground truth - {}", scan.display()),
            )?;
            println!("PNG: {}", p.display());
        }
        Ok(())
    }
}
