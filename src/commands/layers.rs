//! `semgrid layers`.

use super::{kitti_points, MapArgs};
use anyhow::Result;
use clap::Args;
use gridcore::{COLS, LAYER_COUNT, ROWS};
use semgrid::mapper::Mapper;
use std::path::PathBuf;

/// Compute the grid map of one scan; write it as float32 .npy of shape (5, 501, 1001).
#[derive(Args)]
pub struct LayersArgs {
    /// The scan (.bin).
    scan: PathBuf,
    /// Output .npy file.
    #[arg(short, long)]
    out: PathBuf,
    /// Also write one colour-mapped PNG per layer into this directory.
    #[arg(long)]
    png: Option<PathBuf>,
    #[command(flatten)]
    map: MapArgs,
}

impl LayersArgs {
    /// Computes and writes the layers.
    pub fn run(self) -> Result<()> {
        let (scan, out, map) = (&self.scan, &self.out, &self.map);
        let bytes = semgrid::io::read_scan_bytes(scan)?;
        let points = kitti_points(&bytes, scan)?;
        let mut mapper = Mapper::new(map.mode(), map.config())?;
        let stats = mapper.compute(&points)?;
        semgrid::io::write_npy_f32(
            out,
            &[LAYER_COUNT as u64, ROWS as u64, COLS as u64],
            mapper.layers().as_slice(),
        )?;
        println!(
            "{}: {} points, {} used, {} outside the grid, {} skipped (not finite) -> {}",
            scan.display(),
            stats.points,
            stats.used,
            stats.outside_grid,
            stats.skipped_non_finite,
            out.display()
        );
        if let Some(dir) = &self.png {
            let stem = scan.file_stem().and_then(|s| s.to_str()).unwrap_or("scan");
            let sub = format!("- {stem} ({})", map.mode().name());
            let paths = semgrid::render::write_layer_pngs(
                dir,
                stem,
                &mapper.layers(),
                map.height_offset,
                &sub,
            )?;
            println!(
                "PNGs: {}",
                paths
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        Ok(())
    }
}
