use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use gridcore::{MapperConfig, Mode, StridedPoints, COLS, LAYER_COUNT, ROWS};
use semgrid::mapper::Mapper;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
#[command(version, about = "Semantic grid maps from sparse LiDAR")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Compute the five-layer grid map of one scan and write it as float32 .npy (5, 501, 1001).
    Layers {
        scan: PathBuf,
        #[arg(short, long)]
        out: PathBuf,
        #[arg(long, default_value = "exact")]
        mode: ModeArg,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: BenchCmd,
    },
}

#[derive(Subcommand)]
enum BenchCmd {
    /// Time the layer computation of one scan.
    Layers {
        scan: PathBuf,
        #[arg(long, default_value = "exact")]
        mode: ModeArg,
        #[arg(long, default_value_t = 50)]
        reps: usize,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum ModeArg {
    Exact,
    Polar,
}
impl From<ModeArg> for Mode {
    fn from(m: ModeArg) -> Mode {
        match m {
            ModeArg::Exact => Mode::Exact,
            ModeArg::Polar => Mode::Polar,
        }
    }
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("semgrid: error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Layers { scan, out, mode } => {
            let bytes = semgrid::io::read_scan_bytes(&scan)?;
            let points = StridedPoints::from_kitti_bytes(&bytes).context("scan")?;
            let mut mapper = Mapper::new(mode.into(), MapperConfig::default())?;
            let stats = mapper.compute(&points);
            semgrid::io::write_npy_f32(
                &out,
                &[LAYER_COUNT as u64, ROWS as u64, COLS as u64],
                mapper.layers().as_slice(),
            )?;
            println!("{stats:?}");
            Ok(())
        }
        Cmd::Bench {
            what: BenchCmd::Layers { scan, mode, reps },
        } => {
            let bytes = semgrid::io::read_scan_bytes(&scan)?;
            let points = StridedPoints::from_kitti_bytes(&bytes).context("scan")?;
            let mode: Mode = mode.into();
            let mut mapper = Mapper::new(mode, MapperConfig::default())?;
            mapper.compute(&points);
            let mut ms = Vec::with_capacity(reps);
            for _ in 0..reps.max(1) {
                let t = Instant::now();
                std::hint::black_box(mapper.compute(&points));
                ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
            ms.sort_by(f64::total_cmp);
            println!(
                "layers mode={} points={} median_ms={:.3} min_ms={:.3} max_ms={:.3}",
                mode.name(),
                points.len(),
                ms[ms.len() / 2],
                ms[0],
                ms[ms.len() - 1]
            );
            Ok(())
        }
    }
}
