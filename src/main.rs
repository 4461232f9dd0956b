//! The `semgrid` command-line tool.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use gridcore::{MapperConfig, Mode, StridedPoints, COLS, LAYER_COUNT, ROWS};
use indicatif::{ParallelProgressIterator, ProgressBar, ProgressStyle};
use rayon::prelude::*;
use semgrid::mapper::{build_lut, Mapper};
use semgrid::simulate::{simulate, SimConfig};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Semantic grid maps from sparse LiDAR.
///
/// Turns single LiDAR scans (KITTI / SemanticKITTI `.bin`: float32 x, y, z, remission) into
/// five-layer bird's-eye grid maps: 501 rows x 1001 columns of 0.1 m cells around the sensor
/// (x forward in [-50.05, 50.05) m, y left in (-25.05, 25.05] m). Layers, in order: mean
/// intensity, min detected height, max detected height, observability (rays passing through
/// the cell) and min observed height. Empty cells are NaN (observability: 0).
#[derive(Parser)]
#[command(version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Simulate a short sequence, compute every scan's grid map and write PNGs of each layer.
    Demo {
        /// Output directory (the sequence goes to OUT/sim, grid maps to OUT/layers, PNGs to OUT/png).
        #[arg(long, default_value = "demo-out")]
        out: PathBuf,
        /// Number of scans to simulate.
        #[arg(long, default_value_t = 5)]
        scans: usize,
        /// Seed of the simulated scene.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[command(flatten)]
        map: MapArgs,
    },
    /// Write a synthetic SemanticKITTI sequence: OUT/sequences/00/{velodyne,labels,poses.txt,calib.txt,times.txt}.
    Simulate {
        /// Output root (a SemanticKITTI dataset root).
        #[arg(long)]
        out: PathBuf,
        /// Number of scans (10 Hz).
        #[arg(long, default_value_t = 10)]
        scans: usize,
        /// Seed: the same seed gives the same files.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Compute the grid map of one scan; write it as float32 .npy of shape (5, 501, 1001).
    Layers {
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
    },
    /// Benchmarks that print measured figures.
    Bench {
        #[command(subcommand)]
        what: BenchCmd,
    },
}

#[derive(Subcommand)]
enum BenchCmd {
    /// Time the layer computation of one scan: single thread, warm mapper, file already read.
    ///
    /// Prints as its last line: layers mode=<mode> points=<n> median_ms=<x> min_ms=<y> max_ms=<z>
    Layers {
        /// The scan (.bin).
        scan: PathBuf,
        #[command(flatten)]
        map: MapArgs,
        /// Timed repetitions (after one warm-up).
        #[arg(long, default_value_t = 50)]
        reps: usize,
    },
    /// Measure the polar mode's error against exact mode on scans (the README's tolerances).
    ///
    /// Prints per scan: observability relative L1 error, observed-mask agreement, and the p50 /
    /// p99 absolute error of min observed height with the share within 2 cm.
    Accuracy {
        /// Scans (.bin).
        #[arg(required = true)]
        scans: Vec<PathBuf>,
    },
}

#[derive(Args, Clone, Copy)]
struct MapArgs {
    /// exact: per-ray cartesian traversal (the reference); polar: polar accumulation remapped
    /// through a lookup table (the paper's method, faster, approximate dense layers).
    #[arg(long, default_value = "exact")]
    mode: ModeArg,
    /// Added to every height [m]; e.g. 1.73 for heights above the ground on the KITTI car.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    height_offset: f32,
}

impl MapArgs {
    fn config(&self) -> Result<MapperConfig> {
        if !self.height_offset.is_finite() {
            bail!("--height-offset must be a finite number of metres");
        }
        Ok(MapperConfig::default().with_height_offset(self.height_offset))
    }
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
        Cmd::Demo {
            out,
            scans,
            seed,
            map,
        } => demo(&out, scans, seed, map),
        Cmd::Simulate { out, scans, seed } => {
            let pb = bar(scans as u64, "simulating");
            let cfg = SimConfig {
                scans,
                seed,
                ..SimConfig::default()
            };
            let s = simulate(&out, &cfg, &|| pb.inc(1))?;
            pb.finish_and_clear();
            let mean = s.points.iter().sum::<usize>() / s.points.len().max(1);
            println!(
                "wrote {} scans ({} points per scan on average) to {}",
                scans,
                mean,
                s.sequence_dir.display()
            );
            Ok(())
        }
        Cmd::Layers {
            scan,
            out,
            png,
            map,
        } => {
            let bytes = semgrid::io::read_scan_bytes(&scan)?;
            let points = kitti_points(&bytes, &scan)?;
            let mut mapper = Mapper::new(map.mode.into(), map.config()?)?;
            let stats = mapper.compute(&points);
            write_layers(&out, &mapper)?;
            println!(
                "{}: {} points, {} used, {} outside the grid, {} skipped (not finite) -> {}",
                scan.display(),
                stats.points,
                stats.used,
                stats.outside_grid,
                stats.skipped_non_finite,
                out.display()
            );
            if let Some(dir) = png {
                let stem = scan.file_stem().and_then(|s| s.to_str()).unwrap_or("scan");
                let sub = format!("- {stem} ({})", Mode::from(map.mode).name());
                let paths = semgrid::render::write_layer_pngs(
                    &dir,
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
        Cmd::Bench {
            what: BenchCmd::Layers { scan, map, reps },
        } => {
            let bytes = semgrid::io::read_scan_bytes(&scan)?;
            let points = kitti_points(&bytes, &scan)?;
            let mode: Mode = map.mode.into();
            let mut mapper = Mapper::new(mode, map.config()?)?;
            mapper.compute(&points);
            let mut ms = Vec::with_capacity(reps.max(1));
            for _ in 0..reps.max(1) {
                let t = Instant::now();
                std::hint::black_box(mapper.compute(&points));
                ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
            ms.sort_by(f64::total_cmp);
            if let Some(lut_entries) = mapper.lut_entries() {
                println!("polar lookup table: {lut_entries} entries");
            }
            let f = mapper.footprint();
            println!(
                "mapper storage: {} bytes (layers {}, scratch {}, polar grid {}, lookup table {})",
                f.total(),
                f.layers,
                f.scratch,
                f.polar_grid,
                f.lut
            );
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
        Cmd::Bench {
            what: BenchCmd::Accuracy { scans },
        } => bench_accuracy(&scans),
    }
}

fn bench_accuracy(scans: &[PathBuf]) -> Result<()> {
    let mut exact = Mapper::new(Mode::Exact, MapperConfig::default())?;
    let mut polar = Mapper::new(Mode::Polar, MapperConfig::default())?;
    for scan in scans {
        let bytes = semgrid::io::read_scan_bytes(scan)?;
        let points = kitti_points(&bytes, scan)?;
        exact.compute(&points);
        polar.compute(&points);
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

fn kitti_points<'a>(bytes: &'a [u8], path: &Path) -> Result<StridedPoints<'a>> {
    StridedPoints::from_kitti_bytes(bytes)
        .with_context(|| format!("{}: not a KITTI .bin scan", path.display()))
}

fn write_layers(out: &Path, mapper: &Mapper) -> Result<()> {
    semgrid::io::write_npy_f32(
        out,
        &[LAYER_COUNT as u64, ROWS as u64, COLS as u64],
        mapper.layers().as_slice(),
    )
}

fn bar(n: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(n);
    pb.set_style(
        ProgressStyle::with_template("{msg:>12} [{bar:40}] {pos}/{len} ({eta} left)")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

fn demo(out: &Path, scans: usize, seed: u64, map: MapArgs) -> Result<()> {
    if scans == 0 {
        bail!("--scans must be at least 1");
    }
    let mode: Mode = map.mode.into();
    let config = map.config()?;
    let sim_root = out.join("sim");
    let pb = bar(scans as u64, "simulating");
    let cfg = SimConfig {
        scans,
        seed,
        ..SimConfig::default()
    };
    let sim = simulate(&sim_root, &cfg, &|| pb.inc(1))?;
    pb.finish_and_clear();
    println!(
        "simulated {} scans of SemanticKITTI sequence 00 into {}",
        scans,
        sim.sequence_dir.display()
    );

    let lut = match mode {
        Mode::Polar => Some(build_lut(gridcore::PolarConfig::default())?),
        Mode::Exact => None,
    };
    let layers_dir = out.join("layers");
    let png_dir = out.join("png");
    let pb = bar(scans as u64, "grid maps");
    let t = Instant::now();
    (0..scans)
        .into_par_iter()
        .progress_with(pb.clone())
        .map_init(
            || Mapper::with_lut(mode, config, lut.clone()),
            |mapper, k| -> Result<()> {
                let mapper = mapper.as_mut().map_err(|e| anyhow::anyhow!("{e:#}"))?;
                let scan = sim
                    .sequence_dir
                    .join("velodyne")
                    .join(format!("{k:06}.bin"));
                let bytes = semgrid::io::read_scan_bytes(&scan)?;
                mapper.compute(&kitti_points(&bytes, &scan)?);
                write_layers(&layers_dir.join(format!("{k:06}.npy")), mapper)?;
                let sub = format!("- scan {k:06} ({})", mode.name());
                semgrid::render::write_layer_pngs(
                    &png_dir,
                    &format!("{k:06}"),
                    &mapper.layers(),
                    map.height_offset,
                    &sub,
                )?;
                Ok(())
            },
        )
        .collect::<Result<Vec<()>>>()?;
    pb.finish_and_clear();
    println!(
        "computed {} grid maps ({} mode) in {:.2} s: float32 (5, 501, 1001) .npy in {}",
        scans,
        mode.name(),
        t.elapsed().as_secs_f64(),
        layers_dir.display()
    );
    println!(
        "PNGs of each layer in {} (e.g. {})",
        png_dir.display(),
        png_dir.join("000000_observability.png").display()
    );
    Ok(())
}
