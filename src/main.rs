//! The `semgrid` command-line tool.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use gridcore::{MapperConfig, Mode, StridedPoints, COLS, LAYER_COUNT, ROWS};
use indicatif::{ProgressBar, ProgressStyle};
use semgrid::mapper::Mapper;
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
    /// Simulate a short sequence and generate its dataset: layers, sparse and dense ground truth,
    /// PNGs; then predict every scan with the committed demo model (models/demo-m3l-ido.onnx),
    /// draw each prediction above its ground truth and print the Sparse and Dense Eval tables.
    Demo {
        /// Output directory (the sequence goes to OUT/sim, the dataset to OUT/dataset).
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
    /// Write a synthetic SemanticKITTI sequence: OUT/sequences/NN/{velodyne,labels,poses.txt,calib.txt,times.txt}.
    ///
    /// The seed draws the street (road width, parking lanes, sidewalks, verge, cross streets,
    /// density of trees, parking and other ground) and everything on it: simulate several
    /// seeds as several sequences for a training set, and a seed not among them to test on.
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
        /// Sequence number: writes OUT/sequences/NN (two digits, e.g. 8 -> 08).
        #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..100))]
        sequence: u32,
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
    /// Generate a dataset from a SemanticKITTI root: per scan the five layers, the sparse and
    /// (with --dense) the dense semantic ground truth as .npy, a manifest, the label distribution.
    ///
    /// Writes OUT/sequences/SS/{layers,sparse_gt,dense_gt,png,stats}/NNNNNN.*: layers float32
    /// (5, 501, 1001); ground truth uint8 (501, 1001), 255 = unlabeled, classes as in `semgrid
    /// eval`; .npy, or .npz with --compress. Scans already done (their stats file exists) are
    /// skipped, so a rerun resumes.
    /// OUT/settings.json records the settings; a rerun with other settings is refused.
    Dataset {
        /// SemanticKITTI root (holding sequences/SS/velodyne, labels, poses.txt, calib.txt).
        root: PathBuf,
        /// Output root.
        #[arg(short, long)]
        out: PathBuf,
        /// Sequences to process, comma-separated (default: all).
        #[arg(long, value_delimiter = ',')]
        sequences: Option<Vec<String>>,
        /// Also write dense ground truth (needs poses.txt and calib.txt).
        #[arg(long)]
        dense: bool,
        /// Maximum range r [m]: dense ground truth aggregates the scans within 2 r.
        #[arg(long, default_value_t = 50.0)]
        max_range: f64,
        /// SemanticKITTI YAML config whose learning_map replaces the built-in label map.
        #[arg(long)]
        label_config: Option<PathBuf>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// Also write PNGs: each layer, and the ground truth beside the max detected height.
        #[arg(long)]
        png: bool,
        /// Process shard K of N (e.g. 3/8): a deterministic, contiguous 1/N of all scans, for
        /// cluster array jobs; the shards' manifests merge into OUT/manifest.json.
        #[arg(long, value_parser = parse_shard)]
        shard: Option<(usize, usize)>,
        /// Write the arrays compressed, as .npz (zip, deflate level 1; ~4.5x smaller) instead of
        /// .npy. NumPy reads them as they are (`np.load(f)["arr_0"]`); `semgrid eval`, the
        /// training package and `predict` read either format.
        #[arg(long)]
        compress: bool,
        #[command(flatten)]
        map: MapArgs,
    },
    /// Encode one labelled scan as its sparse ground truth: uint8 .npy (501, 1001), 255 = unlabeled.
    Encode {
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
    },
    /// Evaluate predicted semantic grids against ground truth: per-class IoU and mIoU.
    ///
    /// Predictions are uint8 (501, 1001) .npy files with the same relative paths as the ground
    /// truth under --gt. Classes: 0 vehicle, 1 person, 2 two-wheel, 3 rider, 4 road, 5 sidewalk,
    /// 6 other-ground, 7 building, 8 object, 9 vegetation, 10 trunk, 11 terrain; 255 unlabeled
    /// (ground-truth cells with 255 are skipped). With --observed-from, cells whose layers show
    /// observability 0 and no detection are skipped too (Dense Eval).
    Eval {
        /// Directory of predictions.
        #[arg(long)]
        pred: PathBuf,
        /// Directory of ground truth.
        #[arg(long)]
        gt: PathBuf,
        /// Directory of the layers .npy files (same relative paths) for Dense Eval.
        #[arg(long)]
        observed_from: Option<PathBuf>,
        /// Write the table as CSV here.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write the results as JSON here: {"miou", "iou": {class: ..}, "confusion": [[..]], ..}.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write the confusion matrix as a PNG here.
        #[arg(long)]
        png: Option<PathBuf>,
    },
    /// Predict semantic grids with a contract-v1 model (ONNX): one uint8 (501, 1001) .npy of
    /// class ids per layers file, under the same relative name in -o (what `semgrid eval
    /// --pred` reads). Files already predicted are skipped, so a rerun resumes.
    ///
    /// ONNX Runtime 1.31 is loaded from ORT_DYLIB_PATH, else from target/onnxruntime/1.31.1,
    /// where the first run fetches the onnxruntime wheel from PyPI with pip (said on screen).
    #[cfg(feature = "infer")]
    Predict {
        /// The model (e.g. models/demo-m3l-ido.onnx).
        model: PathBuf,
        /// Folder of layers files, (5, 501, 1001) float32 .npy or .npz, searched recursively
        /// (e.g. a dataset's sequences/08/layers).
        layers: PathBuf,
        /// Output folder.
        #[arg(short, long)]
        out: PathBuf,
        #[command(flatten)]
        gpu: ProviderArgs,
        /// Scans per run of the model (1-64). A GPU may gain from larger batches; on the CPU they
        /// were not faster in our measurements.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
        batch: u64,
        /// Also write each scan's per-class probabilities (softmax of the logits) into this
        /// folder: (12, 501, 1001) float32 .npy, class after class, same relative names (24 MB
        /// per scan).
        #[arg(long, value_name = "DIR")]
        probabilities: Option<PathBuf>,
    },
    /// The whole chain on a SemanticKITTI root: layers and ground truth (as `semgrid dataset`,
    /// dense where poses exist), a model's prediction of every scan, one PNG per scan of the
    /// prediction above the sparse and dense ground truth, and the Sparse and Dense Eval tables.
    ///
    /// Writes OUT/dataset (as `semgrid dataset`), OUT/pred/sequences/SS/NNNNNN.npy (uint8 class
    /// ids) and OUT/png/SS_NNNNNN.png. Reruns resume.
    #[cfg(feature = "infer")]
    Run {
        /// The model (e.g. models/demo-m3l-ido.onnx).
        model: PathBuf,
        /// SemanticKITTI root (sequences/SS/velodyne, labels, poses.txt, calib.txt).
        root: PathBuf,
        /// Output folder.
        #[arg(short, long)]
        out: PathBuf,
        /// Sequences, comma-separated (default: all).
        #[arg(long, value_delimiter = ',')]
        sequences: Option<Vec<String>>,
        #[command(flatten)]
        gpu: ProviderArgs,
        /// Worker threads for the layers and ground truth (default: all cores).
        #[arg(long)]
        jobs: Option<usize>,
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
    /// Time the layer computation of one scan: warm mapper, file already read; one thread, or
    /// the scan split into --threads parts on as many threads (the same layers, bit for bit).
    /// Several scans are computed in turn, as a sequence comes in, each timed on its own: a
    /// mapper empties the cells that the previous scan touched and the new one does not, which
    /// one scan computed again and again never needs.
    ///
    /// Prints as its last line: layers mode=<mode> points=<n> median_ms=<x> min_ms=<y> max_ms=<z>
    /// (with several scans: n is their mean number of points, the times those of single scans)
    Layers {
        /// The scan (.bin), or several, computed in turn.
        #[arg(required = true, num_args = 1..)]
        scans: Vec<PathBuf>,
        #[command(flatten)]
        map: MapArgs,
        /// Timed repetitions (after one warm-up).
        #[arg(long, default_value_t = 50)]
        reps: usize,
        /// Threads (1-16): 1 is the single-threaded call; N splits the scan into N parts run on
        /// a pool of N threads.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=16))]
        threads: u64,
    },
    /// The floor under a layer computation: read every point of the scan once and write the
    /// five planes once, nothing else, single thread (what no mapper can beat).
    ///
    /// Prints as its last line: floor points=<n> median_ms=<x> min_ms=<y> max_ms=<z>
    Floor {
        /// The scan (.bin).
        scan: PathBuf,
        /// Timed repetitions (after one warm-up).
        #[arg(long, default_value_t = 50)]
        reps: usize,
    },
    /// Time the dense ground truth of one frame: single thread, the aggregated scans already in
    /// memory. Simulates a sequence long enough for the frame to aggregate --scans scans.
    ///
    /// Prints as its last line: dense scans=<n> points=<total> median_ms=<x> min_ms=<y> max_ms=<z>
    Dense {
        /// Scans to aggregate.
        #[arg(long, default_value_t = 150)]
        scans: usize,
        /// Timed repetitions.
        #[arg(long, default_value_t = 5)]
        reps: usize,
    },
    /// Time dataset generation (layers, sparse and dense ground truth) of a simulated sequence
    /// with 1 and with 2 worker threads; prints scans per second for each.
    Dataset {
        /// Scans to simulate and process.
        #[arg(long, default_value_t = 40)]
        scans: usize,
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
    /// Time a model on one grid: the whole Segmenter call (normalise + run + argmax) against a
    /// bare ONNX Runtime run of the same session on the same prepared input, interleaved, in
    /// this process. The grid is a simulated scan's layers unless --layers gives a file.
    ///
    /// Prints as its last line: infer provider=<p> model=<name> median_ms=<x> min_ms=<y>
    /// max_ms=<z> overhead_pct=<o> (the medians' difference over the bare run's median).
    #[cfg(feature = "infer")]
    Infer {
        /// The model (.onnx).
        model: PathBuf,
        #[command(flatten)]
        gpu: ProviderArgs,
        /// Timed repetitions of each (after one warm-up).
        #[arg(long, default_value_t = 20)]
        reps: usize,
        /// A layers file (5, 501, 1001) to feed instead of a simulated scan's.
        #[arg(long)]
        layers: Option<PathBuf>,
    },
    /// Time scan -> layers -> semantic grid on one scan, by stage (medians), so that a user sees
    /// where the time goes: layers (the mapper, one thread), normalise, run (ONNX Runtime),
    /// argmax.
    ///
    /// Prints as its last line: pipeline model=<name> provider=<p> points=<n> layers_ms=<a>
    /// normalise_ms=<b> run_ms=<c> argmax_ms=<d> total_ms=<sum>
    #[cfg(feature = "infer")]
    Pipeline {
        /// The scan (.bin).
        scan: PathBuf,
        /// The model (.onnx).
        model: PathBuf,
        #[command(flatten)]
        map: MapArgs,
        #[command(flatten)]
        gpu: ProviderArgs,
        /// Timed repetitions (after one warm-up).
        #[arg(long, default_value_t = 10)]
        reps: usize,
    },
}

/// Where a model runs.
#[cfg(feature = "infer")]
#[derive(Args, Clone)]
struct ProviderArgs {
    /// Execution provider: cpu, cuda, tensorrt (builds with the `cuda` / `tensorrt` features and
    /// an ONNX Runtime with them, via ORT_DYLIB_PATH), or auto (the best available; a GPU
    /// provider that cannot be used falls back to the CPU with a warning).
    #[arg(long, default_value = "auto")]
    provider: String,
    /// Make a fallback from the GPU provider to the CPU an error.
    #[arg(long)]
    require_gpu: bool,
    /// GPU device id.
    #[arg(long, default_value_t = 0)]
    device: i32,
    /// ONNX Runtime intra-op threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Where TensorRT keeps the engines it builds, so that later runs start fast (tensorrt
    /// provider only).
    #[arg(long, value_name = "DIR")]
    tensorrt_cache: Option<PathBuf>,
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
    restore_sigpipe();
    if let Err(e) = run(Cli::parse()) {
        eprintln!("semgrid: error: {e:#}");
        std::process::exit(1);
    }
}

/// Rust ignores SIGPIPE, so `semgrid ... | head` would panic on the closed pipe; a command-line
/// tool should end quietly there instead, as C tools do.
#[cfg(unix)]
fn restore_sigpipe() {
    // SAFETY: resetting a signal's disposition to its default before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(not(unix))]
fn restore_sigpipe() {}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Demo {
            out,
            scans,
            seed,
            map,
        } => demo(&out, scans, seed, map),
        Cmd::Simulate {
            out,
            scans,
            seed,
            sequence,
        } => simulate_cmd(&out, scans, seed, sequence),
        Cmd::Layers {
            scan,
            out,
            png,
            map,
        } => layers(&scan, &out, png.as_deref(), &map),
        #[cfg(feature = "infer")]
        Cmd::Predict {
            model,
            layers,
            out,
            gpu,
            batch,
            probabilities,
        } => {
            let options = semgrid::predict::PredictOptions {
                batch: batch as usize,
                probabilities,
            };
            predict(&model, &layers, &out, &gpu, &options)
        }
        #[cfg(feature = "infer")]
        Cmd::Run {
            model,
            root,
            out,
            sequences,
            gpu,
            jobs,
            map,
        } => run_chain(&model, &root, &out, sequences, &gpu, jobs, &map),
        Cmd::Bench {
            what:
                BenchCmd::Layers {
                    scans,
                    map,
                    reps,
                    threads,
                },
        } => bench_layers(&scans, &map, reps, threads as usize),
        Cmd::Bench {
            what: BenchCmd::Floor { scan, reps },
        } => bench_floor(&scan, reps),
        Cmd::Bench {
            what: BenchCmd::Accuracy { scans },
        } => bench_accuracy(&scans),
        #[cfg(feature = "infer")]
        Cmd::Bench {
            what:
                BenchCmd::Infer {
                    model,
                    gpu,
                    reps,
                    layers,
                },
        } => bench_infer(&model, &gpu, reps, layers.as_deref()),
        #[cfg(feature = "infer")]
        Cmd::Bench {
            what:
                BenchCmd::Pipeline {
                    scan,
                    model,
                    map,
                    gpu,
                    reps,
                },
        } => bench_pipeline(&scan, &model, &map, &gpu, reps),
        Cmd::Bench {
            what: BenchCmd::Dense { scans, reps },
        } => bench_dense(scans, reps),
        Cmd::Bench {
            what: BenchCmd::Dataset { scans },
        } => bench_dataset(scans),
        Cmd::Dataset {
            root,
            out,
            sequences,
            dense,
            max_range,
            label_config,
            jobs,
            png,
            shard,
            compress,
            map,
        } => {
            map.config()?;
            dataset(&semgrid::dataset::DatasetOptions {
                root,
                out,
                sequences,
                dense,
                mode: map.mode.into(),
                height_offset: map.height_offset,
                max_range,
                label_config,
                jobs,
                png,
                shard,
                compress,
            })
        }
        Cmd::Encode {
            scan,
            labels,
            out,
            label_config,
            png,
        } => encode(&scan, &labels, &out, &label_config, png.as_deref()),
        Cmd::Eval {
            pred,
            gt,
            observed_from,
            csv,
            json,
            png,
        } => eval(
            &pred,
            &gt,
            observed_from.as_deref(),
            csv.as_deref(),
            json.as_deref(),
            png.as_deref(),
        ),
    }
}

/// `semgrid predict`.
#[cfg(feature = "infer")]
fn predict(
    model: &Path,
    layers: &Path,
    out: &Path,
    gpu: &ProviderArgs,
    predict: &semgrid::predict::PredictOptions,
) -> Result<()> {
    let options = segmenter_options(gpu)?;
    let s =
        semgrid::predict::predict_dir(model, layers, out, options, predict, &|n| bar(n, "grids"))?;
    println!(
        "predicted {} grids in {:.1} s, {} already done; output in {}",
        s.predicted,
        s.seconds,
        s.skipped,
        out.display()
    );
    Ok(())
}

/// Segmenter options from the command line.
#[cfg(feature = "infer")]
fn segmenter_options(gpu: &ProviderArgs) -> Result<gridinfer::SegmenterOptions> {
    let provider: gridinfer::Provider = gpu.provider.parse().map_err(|e| anyhow::anyhow!("{e}"))?;
    let options = gridinfer::SegmenterOptions::default()
        .with_provider(provider)
        .with_intra_threads(gpu.threads)
        .with_device_id(gpu.device)
        .with_require_gpu(gpu.require_gpu);
    Ok(match &gpu.tensorrt_cache {
        Some(dir) => options.with_tensorrt_cache(dir),
        None => options,
    })
}

/// `semgrid run`, and the end of `semgrid demo`.
#[cfg(feature = "infer")]
#[allow(clippy::too_many_arguments)]
fn run_chain(
    model: &Path,
    root: &Path,
    out: &Path,
    sequences: Option<Vec<String>>,
    gpu: &ProviderArgs,
    jobs: Option<usize>,
    map: &MapArgs,
) -> Result<()> {
    map.config()?;
    let options = segmenter_options(gpu)?;
    let dataset = semgrid::dataset::DatasetOptions {
        root: root.to_path_buf(),
        out: out.join("dataset"),
        sequences,
        dense: true,
        mode: map.mode.into(),
        height_offset: map.height_offset,
        max_range: 50.0,
        label_config: None,
        jobs,
        png: false,
        shard: None,
        compress: false,
    };
    let s = semgrid::pipeline::run(model, dataset, out, options, &|n, what| bar(n, what))?;
    println!("layers and ground truth: {}", s.dataset.display());
    println!(
        "predictions ({}): {}",
        semgrid::pipeline::model_name(model),
        s.predictions.display()
    );
    if let Some(first) = s.pngs.first() {
        println!(
            "PNGs, prediction above the ground truth: {} ({} files)",
            first.display(),
            s.pngs.len()
        );
    }
    match (&s.sparse, &s.dense) {
        (None, None) => println!("no labels under {}: nothing to evaluate", root.display()),
        _ => {
            for (kind, eval) in [("Sparse", &s.sparse), ("Dense", &s.dense)] {
                if let Some((m, scans)) = eval {
                    print!("{}", semgrid::report::iou_table(m, kind, *scans));
                }
            }
        }
    }
    Ok(())
}

/// `semgrid simulate`.
fn simulate_cmd(out: &Path, scans: usize, seed: u64, sequence: u32) -> Result<()> {
    let s = simulate_with_bar(out, scans, seed, sequence)?;
    let mean = s.points.iter().sum::<usize>() / s.points.len().max(1);
    println!(
        "wrote {} scans ({} points per scan on average) to {}",
        scans,
        mean,
        s.sequence_dir.display()
    );
    Ok(())
}

/// `semgrid layers`.
fn layers(scan: &Path, out: &Path, png: Option<&Path>, map: &MapArgs) -> Result<()> {
    let bytes = semgrid::io::read_scan_bytes(scan)?;
    let points = kitti_points(&bytes, scan)?;
    let mut mapper = Mapper::new(map.mode.into(), map.config()?)?;
    let stats = mapper.compute(&points)?;
    write_layers(out, &mapper)?;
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

/// `semgrid bench layers`: the last line is the figure.
fn bench_layers(scans: &[PathBuf], map: &MapArgs, reps: usize, threads: usize) -> Result<()> {
    let bytes = scans
        .iter()
        .map(|scan| semgrid::io::read_scan_bytes(scan))
        .collect::<Result<Vec<_>>>()?;
    let scans = bytes
        .iter()
        .zip(scans)
        .map(|(bytes, scan)| kitti_points(bytes, scan))
        .collect::<Result<Vec<_>>>()?;
    let mode: Mode = map.mode.into();
    let mut mapper = Mapper::new(mode, map.config()?)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let compute = |m: &mut Mapper, points: &StridedPoints<'_>| {
        if threads == 1 {
            m.compute(points)
        } else {
            pool.install(|| m.compute_parallel(points, threads))
        }
    };
    for points in &scans {
        compute(&mut mapper, points)?;
    }
    let mut ms = Vec::with_capacity(reps.max(1) * scans.len());
    for _ in 0..reps.max(1) {
        for points in &scans {
            let (r, t) = time_ms(|| std::hint::black_box(compute(&mut mapper, points)));
            r?;
            ms.push(t);
        }
    }
    println!(
        "threads: {threads} ({})",
        if threads == 1 {
            "the single-threaded call".to_string()
        } else {
            format!("the scan in {threads} parts on {threads} rayon threads")
        }
    );
    let (median, min, max) = spread(&mut ms);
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
    let total: usize = scans.iter().map(|p| p.len()).sum();
    if scans.len() > 1 {
        println!("scans: {} in turn, {total} points", scans.len());
    }
    println!(
        "layers mode={} points={} median_ms={median:.3} min_ms={min:.3} max_ms={max:.3}",
        mode.name(),
        (total + scans.len() / 2) / scans.len(),
    );
    Ok(())
}

/// `semgrid bench floor`.
fn bench_floor(scan: &Path, reps: usize) -> Result<()> {
    let bytes = semgrid::io::read_scan_bytes(scan)?;
    let points = kitti_points(&bytes, scan)?;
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
    let mut ms = Vec::with_capacity(reps.max(1));
    for _ in 0..reps.max(1) {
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

/// `semgrid encode`.
fn encode(
    scan: &Path,
    labels: &Path,
    out: &Path,
    label_config: &Option<PathBuf>,
    png: Option<&Path>,
) -> Result<()> {
    let map = label_map(label_config)?;
    let bytes = semgrid::io::read_scan_bytes(scan)?;
    let n = kitti_points(&bytes, scan)?.len();
    let scan_l = semgrid::groundtruth::LabelledScan {
        labels: semgrid::kitti::read_labels(labels, n)?,
        bytes,
    };
    let mut gt = semgrid::groundtruth::GtBuilder::new(map, 50.0)?;
    let mut grid = vec![0u8; gridcore::CELLS];
    let labelled = gt.sparse(&scan_l, &mut grid)?;
    semgrid::io::write_npy_u8(out, &[ROWS as u64, COLS as u64], &grid)?;
    println!(
        "{}: {labelled} labelled cells -> {}",
        scan.display(),
        out.display()
    );
    if let Some(p) = png {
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

/// `semgrid eval`.
fn eval(
    pred: &Path,
    gt: &Path,
    observed_from: Option<&Path>,
    csv: Option<&Path>,
    json: Option<&Path>,
    png: Option<&Path>,
) -> Result<()> {
    let (m, scans) = semgrid::eval::evaluate(pred, gt, observed_from)?;
    let kind = if observed_from.is_some() {
        "Dense"
    } else {
        "Sparse"
    };
    print!("{}", semgrid::report::iou_table(&m, kind, scans));
    if let Some(p) = csv {
        let text = semgrid::report::iou_csv(&m);
        semgrid::io::write_atomic(p, |w| Ok(std::io::Write::write_all(w, text.as_bytes())?))?;
        println!("CSV: {}", p.display());
    }
    if let Some(p) = json {
        let report = semgrid::report::IouReport::new(&m, &kind.to_lowercase(), scans);
        let text = serde_json::to_string_pretty(&report)?;
        semgrid::io::write_atomic(p, |w| Ok(std::io::Write::write_all(w, text.as_bytes())?))?;
        println!("JSON: {}", p.display());
    }
    if let Some(p) = png {
        semgrid::render::write_confusion_png(
            p,
            &m,
            &format!("{kind} Eval confusion matrix, {scans} scans"),
        )?;
        println!("PNG: {}", p.display());
    }
    Ok(())
}

/// Median, min and max of timings in ms (sorts them).
fn spread(ms: &mut [f64]) -> (f64, f64, f64) {
    ms.sort_by(f64::total_cmp);
    (ms[ms.len() / 2], ms[0], ms[ms.len() - 1])
}

/// Milliseconds `f` takes.
fn time_ms<R>(f: impl FnOnce() -> R) -> (R, f64) {
    let t = Instant::now();
    let r = f();
    (r, t.elapsed().as_secs_f64() * 1e3)
}

/// `semgrid bench infer`.
#[cfg(feature = "infer")]
fn bench_infer(model: &Path, gpu: &ProviderArgs, reps: usize, layers: Option<&Path>) -> Result<()> {
    let values = match layers {
        Some(p) => semgrid::io::read_layers_f32(p)?,
        None => {
            let cfg = SimConfig::default();
            let (bin, _) = semgrid::simulate::generate_scan(&cfg, 0);
            let mut mapper = Mapper::new(Mode::Exact, MapperConfig::default())?;
            mapper.compute(&kitti_points(&bin, Path::new("simulated scan"))?)?;
            mapper.layers().as_slice().to_vec()
        }
    };
    let view = gridcore::GridLayers::new(&values).map_err(|e| anyhow::anyhow!("layers: {e}"))?;
    let mut seg = gridinfer::Segmenter::try_new(model, segmenter_options(gpu)?)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut grid = vec![0u8; gridcore::CELLS];
    let err = |e: gridinfer::Error| anyhow::anyhow!("{e}");
    seg.segment(&view, &mut grid).map_err(err)?;
    seg.run_prepared(|_| ()).map_err(err)?;
    let (mut full, mut bare) = (Vec::new(), Vec::new());
    for _ in 0..reps.max(1) {
        let (r, ms) = time_ms(|| seg.segment(&view, &mut grid));
        r.map_err(err)?;
        full.push(ms);
        // The same session on the input the call above prepared, nothing around it.
        let (r, ms) = time_ms(|| seg.run_prepared(|_| ()));
        r.map_err(err)?;
        bare.push(ms);
    }
    let (med, min, max) = spread(&mut full);
    let (bare_med, bare_min, _) = spread(&mut bare);
    println!("bare ONNX Runtime run: median_ms={bare_med:.3} min_ms={bare_min:.3}");
    println!(
        "infer provider={} model={} median_ms={med:.3} min_ms={min:.3} max_ms={max:.3} overhead_pct={:.2}",
        seg.provider().name(),
        semgrid::pipeline::model_name(model),
        (med - bare_med) / bare_med * 100.0
    );
    Ok(())
}

/// `semgrid bench pipeline`.
#[cfg(feature = "infer")]
fn bench_pipeline(
    scan: &Path,
    model: &Path,
    map: &MapArgs,
    gpu: &ProviderArgs,
    reps: usize,
) -> Result<()> {
    let bytes = semgrid::io::read_scan_bytes(scan)?;
    let points = kitti_points(&bytes, scan)?;
    let mut mapper = Mapper::new(map.mode.into(), map.config()?)?;
    let mut seg = gridinfer::Segmenter::try_new(model, segmenter_options(gpu)?)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let err = |e: gridinfer::Error| anyhow::anyhow!("{e}");
    let mut logits = vec![0f32; gridcore::CLASSES * gridcore::CELLS];
    let mut grid = vec![0u8; gridcore::CELLS];
    // The argmax is timed on a copy of the logits (taken once), the run without that copy.
    mapper.compute(&points)?;
    seg.logits(&mapper.layers(), &mut logits).map_err(err)?;
    let mut stages: [Vec<f64>; 4] = Default::default();
    for rep in 0..=reps.max(1) {
        let (r, layers_ms) = time_ms(|| mapper.compute(&points));
        r?;
        let (r, norm_ms) = time_ms(|| seg.prepare(&mapper.layers()));
        r.map_err(err)?;
        let (r, run_ms) = time_ms(|| seg.run_prepared(|_| ()));
        r.map_err(err)?;
        let (_, argmax_ms) = time_ms(|| gridinfer::argmax(&logits, &mut grid));
        if rep > 0 {
            for (s, v) in stages
                .iter_mut()
                .zip([layers_ms, norm_ms, run_ms, argmax_ms])
            {
                s.push(v);
            }
        }
    }
    let med: Vec<f64> = stages.iter_mut().map(|s| spread(s).0).collect();
    println!(
        "pipeline model={} provider={} points={} layers_ms={:.3} normalise_ms={:.3} run_ms={:.3} argmax_ms={:.3} total_ms={:.3}",
        semgrid::pipeline::model_name(model),
        seg.provider().name(),
        points.len(),
        med[0],
        med[1],
        med[2],
        med[3],
        med.iter().sum::<f64>()
    );
    Ok(())
}

fn bench_dense(scans: usize, reps: usize) -> Result<()> {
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
    let pb = bar(scans as u64, "simulating");
    simulate(dir.path(), &cfg, &|| pb.inc(1))?;
    pb.finish_and_clear();
    let seq = semgrid::kitti::Sequence::open(dir.path(), "00", true)?;
    let t = scans / 2;
    let reach = cfg.ego_speed * 0.1 * scans as f64;
    let mut gt =
        semgrid::groundtruth::GtBuilder::new(gridcore::LabelMap::default(), reach / 2.0 + 1.0)?;
    let mut cache = semgrid::groundtruth::ScanCache::default();
    let mut out = vec![0u8; gridcore::CELLS];
    let first = gt.dense(&seq, t, &mut cache, &mut out)?;
    let points: usize = (0..seq.scans.len())
        .map(|k| cache.get(&seq, k).map(|s| s.labels.len()))
        .sum::<Result<usize>>()?;
    let mut ms = Vec::new();
    for _ in 0..reps.max(1) {
        let (r, t_ms) = time_ms(|| std::hint::black_box(gt.dense(&seq, t, &mut cache, &mut out)));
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

fn bench_dataset(scans: usize) -> Result<()> {
    let dir = tempfile::tempdir()?;
    let root = dir.path().join("root");
    let cfg = SimConfig {
        scans,
        seed: 1,
        ..SimConfig::default()
    };
    simulate(&root, &cfg, &|| {})?;
    for jobs in [1, 2] {
        let opts = semgrid::dataset::DatasetOptions {
            root: root.clone(),
            out: dir.path().join(format!("out{jobs}")),
            sequences: None,
            dense: true,
            mode: Mode::Exact,
            height_offset: 0.0,
            max_range: 50.0,
            label_config: None,
            jobs: Some(jobs),
            png: false,
            shard: None,
            compress: false,
        };
        let s = semgrid::dataset::run(&opts, &|_| ProgressBar::hidden())?;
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

fn bench_accuracy(scans: &[PathBuf]) -> Result<()> {
    let mut exact = Mapper::new(Mode::Exact, MapperConfig::default())?;
    let mut polar = Mapper::new(Mode::Polar, MapperConfig::default())?;
    for scan in scans {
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

fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (k, n) = s.split_once('/').ok_or("expected K/N, e.g. 2/8")?;
    let k: usize = k
        .trim()
        .parse()
        .map_err(|_| format!("'{k}' is not a number"))?;
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| format!("'{n}' is not a number"))?;
    if n == 0 || k == 0 || k > n {
        return Err(format!("K must be in 1..=N, got {k}/{n}"));
    }
    Ok((k, n))
}

fn label_map(config: &Option<PathBuf>) -> Result<gridcore::LabelMap> {
    match config {
        Some(p) => semgrid::labelconfig::read_label_map(p),
        None => Ok(gridcore::LabelMap::default()),
    }
}

fn dataset(opts: &semgrid::dataset::DatasetOptions) -> Result<()> {
    let s = semgrid::dataset::run(opts, &|n| bar(n, "scans"))?;
    if !s.removed_temp_files.is_empty() {
        eprintln!(
            "removed {} temporary file(s) of a killed run, e.g. {}",
            s.removed_temp_files.len(),
            s.removed_temp_files[0].display()
        );
    }
    let rate = if s.seconds > 0.0 {
        s.computed as f64 / s.seconds
    } else {
        0.0
    };
    println!(
        "computed {} scans in {:.1} s ({:.2} scans/s), {} already done; output in {}",
        s.computed,
        s.seconds,
        rate,
        s.skipped,
        opts.out.display()
    );
    let (sparse, dense, n) = semgrid::dataset::label_distribution(&s.merged);
    if n > 0 {
        print!(
            "{}",
            semgrid::report::label_distribution_table(&sparse, dense.as_ref(), n)
        );
    }
    let agg = s.merged.aggregated_scans();
    if let (Some(lo), Some(hi)) = (agg.iter().min(), agg.iter().max()) {
        println!(
            "dense ground truth aggregated {lo} to {hi} scans per frame (mean {:.1})",
            agg.iter().sum::<usize>() as f64 / agg.len() as f64
        );
    }
    println!("manifest: {}", opts.out.join("manifest.json").display());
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

/// Simulates a sequence of `scans` scans into `out` with a progress bar.
fn simulate_with_bar(
    out: &Path,
    scans: usize,
    seed: u64,
    sequence: u32,
) -> Result<semgrid::simulate::SimSummary> {
    let pb = bar(scans as u64, "simulating");
    let cfg = SimConfig {
        scans,
        seed,
        sequence,
        ..SimConfig::default()
    };
    let sim = simulate(out, &cfg, &|| pb.inc(1))?;
    pb.finish_and_clear();
    Ok(sim)
}

fn demo(out: &Path, scans: usize, seed: u64, map: MapArgs) -> Result<()> {
    if scans == 0 {
        bail!("--scans must be at least 1");
    }
    map.config()?;
    let sim_root = out.join("sim");
    let sim = simulate_with_bar(&sim_root, scans, seed, 0)?;
    println!(
        "simulated {} scans of SemanticKITTI sequence 00 into {}",
        scans,
        sim.sequence_dir.display()
    );
    let data = out.join("dataset");
    let options = semgrid::dataset::DatasetOptions {
        root: sim_root,
        out: data.clone(),
        sequences: None,
        dense: true,
        mode: map.mode.into(),
        height_offset: map.height_offset,
        max_range: 50.0,
        label_config: None,
        jobs: None,
        png: true,
        shard: None,
        compress: false,
    };
    #[cfg(feature = "infer")]
    let predicted = {
        let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/demo-m3l-ido.onnx");
        semgrid::pipeline::run(
            &model,
            options,
            out,
            gridinfer::SegmenterOptions::default(),
            &|n, what| bar(n, what),
        )?
    };
    #[cfg(not(feature = "infer"))]
    dataset(&options)?;
    let png = data.join("sequences/00/png");
    println!(
        "grid maps: {} (float32 (5, 501, 1001) .npy)",
        data.join("sequences/00/layers").display()
    );
    println!(
        "ground truth: {} and {} (uint8 (501, 1001) .npy)",
        data.join("sequences/00/sparse_gt").display(),
        data.join("sequences/00/dense_gt").display()
    );
    println!(
        "PNGs: {} (e.g. {} and {})",
        png.display(),
        png.join("000000_observability.png").display(),
        png.join("000000_dense_gt.png").display()
    );
    #[cfg(feature = "infer")]
    {
        println!(
            "predicted semantic grids (models/demo-m3l-ido.onnx, trained on other simulated streets): {}",
            predicted.predictions.display()
        );
        if let Some(first) = predicted.pngs.first() {
            println!(
                "prediction above the sparse and dense ground truth: {}",
                first.display()
            );
        }
        for (kind, eval) in [("Sparse", &predicted.sparse), ("Dense", &predicted.dense)] {
            if let Some((m, n)) = eval {
                print!("{}", semgrid::report::iou_table(m, kind, *n));
            }
        }
    }
    Ok(())
}
