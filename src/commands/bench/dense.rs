//! `semgrid bench dense`.

use super::{spread, time_ms};
use anyhow::{bail, Result};
use clap::Args;
use semgrid::groundtruth::{GtBuilder, ScanCache};
use semgrid::progress::Bars;
use semgrid::simulate::{simulate, SimConfig};

/// `semgrid bench dense`.
#[derive(Args)]
pub struct DenseBench {
    /// Scans to aggregate.
    #[arg(long, default_value_t = 150)]
    scans: usize,
    /// Timed repetitions.
    #[arg(long, default_value_t = 5)]
    reps: usize,
}

impl DenseBench {
    /// Times one frame's dense ground truth; the last line is the figure.
    pub fn run(self) -> Result<()> {
        let scans = self.scans;
        if scans == 0 {
            bail!("--scans must be at least 1");
        }
        let dir = tempfile::tempdir()?;
        // At 0.8 m per scan, all scans lie within 2 r of the middle frame when r covers half of
        // the track; widen r to make exactly `scans` scans aggregate.
        let cfg = SimConfig {
            scans,
            seed: 1,
            ..SimConfig::default()
        };
        simulate(dir.path(), &cfg, &Bars::new())?;
        let seq = semgrid::kitti::Sequence::open(dir.path(), "00", true)?;
        let t = scans / 2;
        let reach = cfg.ego_speed * 0.1 * scans as f64;
        let mut gt = GtBuilder::new(gridcore::LabelMap::default(), reach / 2.0 + 1.0)?;
        let mut cache = ScanCache::default();
        let mut out = vec![0u8; gridcore::CELLS];
        let first = gt.dense(&seq, t, &mut cache, &mut out)?;
        let points: usize = (0..seq.scans.len())
            .map(|k| cache.get(&seq, k).map(|s| s.labels.len()))
            .sum::<Result<usize>>()?;
        let mut ms = Vec::new();
        for _ in 0..self.reps.max(1) {
            let (r, t_ms) =
                time_ms(|| std::hint::black_box(gt.dense(&seq, t, &mut cache, &mut out)));
            r?;
            ms.push(t_ms);
        }
        let (median, min, max) = spread(&mut ms);
        println!(
            "dense frame {t}: {} labelled cells, {} moving cells",
            first.labelled, first.moving_cells
        );
        println!(
            "dense scans={} points={points} median_ms={median:.1} min_ms={min:.1} max_ms={max:.1}",
            first.aggregated,
        );
        Ok(())
    }
}
