//! `semgrid bench floor`.

use super::{spread, time_ms};
use crate::commands::kitti_points;
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

/// `semgrid bench floor`.
#[derive(Args)]
pub struct FloorBench {
    /// The scan (.bin).
    scan: PathBuf,
    /// Timed repetitions (after one warm-up).
    #[arg(long, default_value_t = 50)]
    reps: usize,
}

impl FloorBench {
    /// Times the floor; the last line is the figure.
    pub fn run(self) -> Result<()> {
        let bytes = semgrid::io::read_scan_bytes(&self.scan)?;
        let points = kitti_points(&bytes, &self.scan)?;
        let mut planes = vec![0f32; gridcore::LAYERS_LEN];
        let pass = |planes: &mut [f32]| {
            // Every field of every point read once (summed so that nothing is optimised away),
            // every value of the five planes written once.
            let s = points
                .iter()
                .fold(0f32, |a, p| a + p.x + p.y + p.z + p.intensity);
            planes.fill(f32::NAN);
            std::hint::black_box((s, &planes[..]));
        };
        pass(&mut planes);
        let mut ms = Vec::with_capacity(self.reps.max(1));
        for _ in 0..self.reps.max(1) {
            let ((), t) = time_ms(|| pass(&mut planes));
            ms.push(t);
        }
        let (median, min, max) = spread(&mut ms);
        println!(
            "floor points={} median_ms={median:.3} min_ms={min:.3} max_ms={max:.3}",
            points.len()
        );
        Ok(())
    }
}
