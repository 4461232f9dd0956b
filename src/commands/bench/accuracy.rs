//! `semgrid bench accuracy`.

use crate::commands::kitti_points;
use anyhow::Result;
use clap::Args;
use gridcore::{MapperConfig, Mode};
use semgrid::mapper::Mapper;
use std::path::PathBuf;

/// `semgrid bench accuracy`.
#[derive(Args)]
pub struct AccuracyBench {
    /// Scans (.bin).
    #[arg(required = true)]
    scans: Vec<PathBuf>,
}

impl AccuracyBench {
    /// Prints each scan's polar-versus-exact error.
    pub fn run(self) -> Result<()> {
        let mut exact = Mapper::new(Mode::Exact, MapperConfig::default())?;
        let mut polar = Mapper::new(Mode::Polar, MapperConfig::default())?;
        for scan in &self.scans {
            let bytes = semgrid::io::read_scan_bytes(scan)?;
            let points = kitti_points(&bytes, scan)?;
            exact.compute(&points)?;
            polar.compute(&points)?;
            let e = semgrid::accuracy::polar_error(&exact.layers(), &polar.layers());
            println!(
                "accuracy scan={} points={} obs_l1={:.4} mask_agreement={:.4} minh_p50_m={:.4} minh_p99_m={:.3} minh_within_2cm={:.3}",
                scan.display(),
                points.len(),
                e.observability_l1,
                e.mask_agreement,
                e.min_height_p50,
                e.min_height_p99,
                e.min_height_within_2cm
            );
        }
        Ok(())
    }
}
