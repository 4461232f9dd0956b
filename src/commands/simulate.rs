//! `semgrid simulate`.

use anyhow::Result;
use clap::Args;
use semgrid::progress::Bars;
use semgrid::simulate::{simulate, SimConfig};
use std::path::PathBuf;

/// Write a synthetic SemanticKITTI sequence: OUT/sequences/NN/{velodyne,labels,poses.txt,calib.txt,times.txt}.
///
/// The seed draws a city: the main street the car drives along (straight or curving), side
/// streets joining it at any angle, every street's road, parking, sidewalks and verge, the
/// terrain, and everything along the streets (buildings, vegetation, poles, parked and moving
/// vehicles, people). The sensor is an HDL-64E model with ray drop, mixed points and the ego
/// roof's shadow (docs/cli.md, Synthetic data). Simulate several seeds as several sequences for
/// a training set, and a seed not among them to test on.
#[derive(Args)]
pub struct SimulateArgs {
    /// Output root (a SemanticKITTI dataset root).
    #[arg(long)]
    out: PathBuf,
    /// Number of scans (10 Hz).
    #[arg(long, default_value_t = 10)]
    scans: usize,
    /// Seed: the same seed gives the same files.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Sequence number: writes OUT/sequences/NN (two digits, e.g. 8 -> 08).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..100))]
    sequence: u32,
}

impl SimulateArgs {
    /// Simulates the sequence.
    pub fn run(self) -> Result<()> {
        let cfg = SimConfig {
            scans: self.scans,
            seed: self.seed,
            sequence: self.sequence,
            ..SimConfig::default()
        };
        let s = simulate(&self.out, &cfg, &Bars::new())?;
        let mean = s.points.iter().sum::<usize>() / s.points.len().max(1);
        println!(
            "wrote {} scans ({} points per scan on average) to {}",
            self.scans,
            mean,
            s.sequence_dir.display()
        );
        Ok(())
    }
}
