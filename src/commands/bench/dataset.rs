//! `semgrid bench dataset`.

use anyhow::Result;
use clap::Args;
use semgrid::dataset::DatasetOptions;
use semgrid::progress::Quiet;
use semgrid::simulate::{simulate, SimConfig};

/// `semgrid bench dataset`.
#[derive(Args)]
pub struct DatasetBench {
    /// Scans to simulate and process.
    #[arg(long, default_value_t = 40)]
    scans: usize,
}

impl DatasetBench {
    /// Times dataset generation with 1 and 2 jobs.
    pub fn run(self) -> Result<()> {
        let dir = tempfile::tempdir()?;
        let root = dir.path().join("root");
        let cfg = SimConfig {
            scans: self.scans,
            seed: 1,
            ..SimConfig::default()
        };
        simulate(&root, &cfg, &Quiet)?;
        for jobs in [1, 2] {
            let opts = DatasetOptions::new(&root, dir.path().join(format!("out{jobs}")))
                .with_dense(true)
                .with_jobs(Some(jobs));
            let s = semgrid::dataset::run(&opts, &Quiet)?;
            let agg = s.merged.aggregated_scans();
            println!(
                "dataset jobs={jobs} scans={} seconds={:.2} scans_per_s={:.2} mean_aggregated={:.1}",
                s.computed,
                s.seconds,
                s.computed as f64 / s.seconds,
                agg.iter().sum::<usize>() as f64 / agg.len().max(1) as f64
            );
        }
        Ok(())
    }
}
