//! `semgrid bench layers`.

use super::{spread, time_ms};
use crate::commands::{kitti_points, MapArgs};
use anyhow::{bail, Context, Result};
use clap::Args;
use gridcore::StridedPoints;
use semgrid::mapper::Mapper;
use std::path::PathBuf;

/// `semgrid bench layers`.
#[derive(Args)]
pub struct LayersBench {
    /// The scan (.bin), or several, computed in turn.
    #[arg(required = true, num_args = 1..)]
    scans: Vec<PathBuf>,
    #[command(flatten)]
    map: MapArgs,
    /// Timed repetitions (after one warm-up).
    #[arg(long, default_value_t = 50)]
    reps: usize,
    /// Threads (1-16): 1 is the single-threaded call; N splits the scan into N parts run on
    /// the calling thread and N - 1 rayon threads.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=16))]
    threads: u64,
    /// With --threads N > 1: also time every repetition on one thread, right beside its
    /// N-thread run (which goes first alternates), and print each repetition's speedup, its
    /// one-thread time over its N-thread time. Each timed run follows an untimed one of the
    /// same thread count and scan, so that it finds the caches as a run of that count leaves
    /// them (with several scans, a scan then follows itself, not the scan before). A pair runs
    /// within milliseconds, so a change of the machine's speed (a shared host's slow spells)
    /// moves both of its times alike, which separate runs of one and N threads do not.
    #[arg(long)]
    speedup: bool,
}

impl LayersBench {
    /// Times the layers; the last line is the figure.
    pub fn run(self) -> Result<()> {
        let threads = self.threads as usize;
        if self.speedup && threads == 1 {
            bail!("--speedup needs --threads 2 or more: it compares N threads with one");
        }
        let bytes = self
            .scans
            .iter()
            .map(|scan| semgrid::io::read_scan_bytes(scan))
            .collect::<Result<Vec<_>>>()?;
        let scans = bytes
            .iter()
            .zip(&self.scans)
            .map(|(bytes, scan)| kitti_points(bytes, scan))
            .collect::<Result<Vec<_>>>()?;
        let mode = self.map.mode();
        let mut mapper = Mapper::new(mode, self.map.config())?;
        if threads > 1 {
            // The calling thread works beside rayon's global pool (`mapper::Rayon`): N - 1
            // workers for N threads.
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads - 1)
                .build_global()
                .context("rayon's global pool")?;
        }
        let compute = |m: &mut Mapper, points: &StridedPoints<'_>, threads: usize| {
            if threads == 1 {
                m.compute(points)
            } else {
                m.compute_parallel(points, threads)
            }
        };
        let timed = |m: &mut Mapper, points: &StridedPoints<'_>, threads: usize| {
            let (r, t) = time_ms(|| std::hint::black_box(compute(m, points, threads)));
            r.map(|_| t)
        };
        // With --speedup, a run of one thread count follows one of the other, which left the
        // caches as that one uses them (on one core's, or spread over the cores'): an untimed
        // run of the same count first puts them as the timed run finds them in a run of its
        // own.
        let settled = |m: &mut Mapper, points: &StridedPoints<'_>, threads: usize| {
            compute(m, points, threads)?;
            timed(m, points, threads)
        };
        for points in &scans {
            compute(&mut mapper, points, threads)?;
            if self.speedup {
                compute(&mut mapper, points, 1)?;
            }
        }
        let reps = self.reps.max(1);
        let mut ms = Vec::with_capacity(reps * scans.len());
        // With --speedup: each repetition's one-thread time, in the order of `ms`.
        let mut one = Vec::with_capacity(if self.speedup { ms.capacity() } else { 0 });
        for rep in 0..reps {
            for points in &scans {
                if !self.speedup {
                    ms.push(timed(&mut mapper, points, threads)?);
                } else if rep % 2 == 0 {
                    one.push(settled(&mut mapper, points, 1)?);
                    ms.push(settled(&mut mapper, points, threads)?);
                } else {
                    ms.push(settled(&mut mapper, points, threads)?);
                    one.push(settled(&mut mapper, points, 1)?);
                }
            }
        }
        // Each pair's speedup, before `spread` sorts the times.
        let mut ratio: Vec<f64> = one.iter().zip(&ms).map(|(a, b)| a / b).collect();
        println!(
            "threads: {threads} ({})",
            if threads == 1 {
                "the single-threaded call".to_string()
            } else {
                format!(
                    "the scan in {threads} parts on the calling thread and {} rayon thread{}",
                    threads - 1,
                    if threads == 2 { "" } else { "s" }
                )
            }
        );
        let (median, min, max) = spread(&mut ms);
        if let Some(lut_entries) = mapper.lut_entries() {
            println!("polar lookup table: {lut_entries} entries");
        }
        println!(
            "layer code: {}",
            if gridcore::isa::avx2_available() {
                "gridcore's AVX2 copy (chosen at run time; GRIDCORE_NO_AVX2=1 for the baseline)"
            } else {
                "the baseline build's (no AVX2 copy on this CPU, or GRIDCORE_NO_AVX2 set)"
            }
        );
        let f = mapper.footprint();
        println!(
            "mapper storage: {} bytes (layers {}, scratch {}, polar grid {}, lookup table {}, parts {})",
            f.total(),
            f.layers,
            f.scratch,
            f.polar_grid,
            f.lut,
            f.parts
        );
        let total: usize = scans.iter().map(|p| p.len()).sum();
        if scans.len() > 1 {
            println!("scans: {} in turn, {total} points", scans.len());
        }
        if self.speedup {
            let (median, min, max) = spread(&mut one);
            println!(
                "one thread, in the same repetitions: median_ms={median:.3} min_ms={min:.3} \
                 max_ms={max:.3}"
            );
            ratio.sort_by(f64::total_cmp);
            // The same ranks as `spread`'s median.
            let at = |q: usize| ratio[(ratio.len() * q / 4).min(ratio.len() - 1)];
            println!(
                "speedup per repetition (one thread's time over {threads} threads'): \
                 median={:.3} quartiles={:.3}-{:.3} min={:.3} max={:.3} repetitions={}",
                at(2),
                at(1),
                at(3),
                at(0),
                at(4),
                ratio.len()
            );
        }
        println!(
            "layers mode={} points={} median_ms={median:.3} min_ms={min:.3} max_ms={max:.3}",
            mode.name(),
            (total + scans.len() / 2) / scans.len(),
        );
        Ok(())
    }
}
