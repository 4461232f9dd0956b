//! Dataset generation over whole SemanticKITTI sequences: per scan the five layers, the sparse
//! and (optionally) the dense ground truth as `.npy`, PNGs on request, a per-scan stats file that
//! marks the scan done, and manifests that record the settings and merge across shards.
//!
//! Output layout: `OUT/sequences/SS/{layers,sparse_gt,dense_gt,png,stats}/NNNNNN.*`,
//! `OUT/settings.json`, `OUT/manifests/shard-K-of-N.json`, `OUT/manifest.json` (all shards
//! merged). Every file is written atomically; a scan counts as done once its stats file exists,
//! so a killed run resumes where it stopped.

use crate::groundtruth::{GtBuilder, LabelledScan, ScanCache};
use crate::io::{write_atomic, write_npy_f32, write_npy_u8, ArrayFormat};
use crate::kitti::Sequence;
use crate::mapper::{build_lut, Mapper, SharedLut};
use crate::progress::Progress;
use crate::report::{histogram, ClassHistogram};
use anyhow::{bail, Context, Result};
use gridcore::{Layer, MapperConfig, Mode, CELLS, COLS, LAYER_COUNT, ROWS};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What to generate.
#[derive(Clone, Debug)]
pub struct DatasetOptions {
    /// SemanticKITTI root (holding `sequences/`).
    pub root: PathBuf,
    /// Output root.
    pub out: PathBuf,
    /// Sequences to process; all under `root/sequences` when `None`.
    pub sequences: Option<Vec<String>>,
    /// Also write dense ground truth.
    pub dense: bool,
    /// Layer computation mode.
    pub mode: Mode,
    /// Height offset \[m\] of the layers.
    pub height_offset: f32,
    /// Maximum range r \[m\]: dense ground truth aggregates scans within 2 r.
    pub max_range: f64,
    /// SemanticKITTI YAML config whose `learning_map` replaces the default label map.
    pub label_config: Option<PathBuf>,
    /// Worker threads (default: all cores).
    pub jobs: Option<usize>,
    /// Also write PNG renderings.
    pub png: bool,
    /// Process shard K of N (1-based K): a contiguous, deterministic 1/N of all scans.
    pub shard: Option<(usize, usize)>,
    /// Write arrays as compressed `.npz` instead of `.npy`.
    pub compress: bool,
}

impl DatasetOptions {
    /// Options for a dataset of every sequence under `root` into `out`: layers (exact mode,
    /// heights in the sensor frame) and sparse ground truth as `.npy`, no dense ground truth, no
    /// PNGs, all cores, one shard, the default label map and maximum range 50 m.
    pub fn new(root: impl Into<PathBuf>, out: impl Into<PathBuf>) -> Self {
        Self {
            root: root.into(),
            out: out.into(),
            sequences: None,
            dense: false,
            mode: Mode::Exact,
            height_offset: 0.0,
            max_range: 50.0,
            label_config: None,
            jobs: None,
            png: false,
            shard: None,
            compress: false,
        }
    }

    /// Only these sequences (all when `None`).
    pub fn with_sequences(mut self, sequences: Option<Vec<String>>) -> Self {
        self.sequences = sequences;
        self
    }

    /// Also dense ground truth.
    pub fn with_dense(mut self, dense: bool) -> Self {
        self.dense = dense;
        self
    }

    /// The layers' mode and height offset \[m\].
    pub fn with_map(mut self, mode: Mode, height_offset: f32) -> Self {
        self.mode = mode;
        self.height_offset = height_offset;
        self
    }

    /// The maximum range r \[m\] of dense ground truth.
    pub fn with_max_range(mut self, metres: f64) -> Self {
        self.max_range = metres;
        self
    }

    /// A SemanticKITTI YAML config whose `learning_map` replaces the default label map.
    pub fn with_label_config(mut self, path: Option<PathBuf>) -> Self {
        self.label_config = path;
        self
    }

    /// Worker threads (all cores when `None`).
    pub fn with_jobs(mut self, jobs: Option<usize>) -> Self {
        self.jobs = jobs;
        self
    }

    /// Also PNG renderings.
    pub fn with_png(mut self, png: bool) -> Self {
        self.png = png;
        self
    }

    /// Shard K of N (see [`check_shard`]).
    pub fn with_shard(mut self, shard: Option<(usize, usize)>) -> Self {
        self.shard = shard;
        self
    }

    /// Compressed `.npz` arrays instead of `.npy`.
    pub fn with_compress(mut self, compress: bool) -> Self {
        self.compress = compress;
        self
    }
}

/// Checks shard `k` of `n`: `1 <= k <= n`.
pub fn check_shard(k: usize, n: usize) -> Result<(), String> {
    if n == 0 || k == 0 || k > n {
        return Err(format!("K must be in 1..=N, got {k}/{n}"));
    }
    Ok(())
}

/// The settings a dataset was generated with; a rerun into the same output must match them.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Settings {
    /// Tool name and version.
    pub tool: String,
    /// `exact` or `polar`.
    pub mode: String,
    /// Height offset of the layers \[m\].
    pub height_offset_m: f32,
    /// Whether dense ground truth is written.
    pub dense: bool,
    /// Maximum range r \[m\].
    pub max_range_m: f64,
    /// `default` or the path of the YAML label config.
    pub label_map: String,
    /// Grid geometry.
    pub grid: String,
    /// Whether PNGs are written.
    pub png: bool,
    /// Whether arrays are compressed `.npz` (absent in datasets written before the option).
    #[serde(default)]
    pub compress: bool,
}

impl Settings {
    /// The format of the dataset's arrays.
    pub fn array_format(&self) -> ArrayFormat {
        if self.compress {
            ArrayFormat::Npz
        } else {
            ArrayFormat::Npy
        }
    }
}

/// What was generated for one scan.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct ScanRecord {
    /// Sequence name.
    pub sequence: String,
    /// Scan index.
    pub scan: usize,
    /// Points in the scan.
    pub points: usize,
    /// Points inside the grid.
    pub used: usize,
    /// Finite points outside the grid.
    pub outside_grid: usize,
    /// Points with a non-finite field.
    pub skipped_non_finite: usize,
    /// Cells per class (last: unlabeled) of the sparse ground truth; absent without labels.
    pub sparse_cells: Option<ClassHistogram>,
    /// Cells per class of the dense ground truth.
    pub dense_cells: Option<ClassHistogram>,
    /// Scans aggregated into the dense ground truth.
    pub aggregated_scans: Option<usize>,
}

/// A shard's (or the merged) manifest.
#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct Manifest {
    /// Settings of the run.
    pub settings: Settings,
    /// Scans, sorted by sequence and index.
    pub scans: Vec<ScanRecord>,
}

impl Manifest {
    /// Scans aggregated per frame of the dense ground truth (empty without dense ground truth).
    pub fn aggregated_scans(&self) -> Vec<usize> {
        self.scans
            .iter()
            .filter_map(|r| r.aggregated_scans)
            .collect()
    }
}

/// What a run did.
#[derive(Debug)]
pub struct DatasetSummary {
    /// Scans computed in this run.
    pub computed: usize,
    /// Scans of this shard already done before.
    pub skipped: usize,
    /// Seconds spent computing.
    pub seconds: f64,
    /// The manifest of all shards found in the output.
    pub merged: Manifest,
    /// Temporary files of killed runs removed at the start (see
    /// [`crate::io::remove_dead_temp_files`]).
    pub removed_temp_files: Vec<PathBuf>,
}

fn scan_dir(out: &Path, seq: &str, what: &str) -> PathBuf {
    out.join("sequences").join(seq).join(what)
}

fn file(out: &Path, seq: &str, what: &str, scan: usize, ext: &str) -> PathBuf {
    scan_dir(out, seq, what).join(format!("{scan:06}.{ext}"))
}

/// Splits `n` items into `parts` contiguous blocks; returns block `k` (0-based).
pub fn shard_range(n: usize, k: usize, parts: usize) -> std::ops::Range<usize> {
    (k * n / parts)..((k + 1) * n / parts)
}

struct Worker {
    mapper: Mapper,
    gt: GtBuilder,
    cache: ScanCache,
    cache_seq: Option<usize>,
    grid: Vec<u8>,
}

/// Runs dataset generation; `progress` hears of every scan computed (stage "scans").
pub fn run(opts: &DatasetOptions, progress: &dyn Progress) -> Result<DatasetSummary> {
    let map = crate::labelconfig::label_map(opts.label_config.as_deref())?;
    let settings = Settings {
        tool: format!("semgrid {}", env!("CARGO_PKG_VERSION")),
        mode: opts.mode.name().to_string(),
        height_offset_m: opts.height_offset,
        dense: opts.dense,
        max_range_m: opts.max_range,
        label_map: opts
            .label_config
            .as_ref()
            .map_or("default".to_string(), |p| p.display().to_string()),
        grid: format!("{ROWS} rows x {COLS} cols, 0.1 m cells, row-major"),
        png: opts.png,
        compress: opts.compress,
    };
    check_settings(&opts.out, &settings)?;
    // A killed run (SIGKILL, power loss) leaves the temporary files it was writing; those of a
    // shard still running into the same folder stay.
    let removed_temp_files = crate::io::remove_dead_temp_files(&opts.out)?;

    let names = match &opts.sequences {
        Some(v) => v.clone(),
        None => Sequence::list(&opts.root)?,
    };
    if names.is_empty() {
        bail!(
            "{}: no sequences found",
            opts.root.join("sequences").display()
        );
    }
    let seqs: Vec<Sequence> = names
        .iter()
        .map(|n| Sequence::open(&opts.root, n, opts.dense))
        .collect::<Result<_>>()?;
    let all: Vec<(usize, usize)> = seqs
        .iter()
        .enumerate()
        .flat_map(|(s, q)| (0..q.scans.len()).map(move |p| (s, p)))
        .collect();
    let (k, n) = opts.shard.unwrap_or((1, 1));
    check_shard(k, n).map_err(|e| anyhow::anyhow!("--shard {k}/{n}: {e}"))?;
    let mine = &all[shard_range(all.len(), k - 1, n)];

    // Done scans keep their records; the others are computed in chunks of consecutive scans,
    // so that a worker's cached neighbours serve the next frame too.
    let mut records: BTreeMap<(String, usize), ScanRecord> = BTreeMap::new();
    let mut todo = Vec::new();
    for &(s, p) in mine {
        let seq = &seqs[s];
        let idx = seq.scans[p].index;
        let stats = file(&opts.out, &seq.name, "stats", idx, "json");
        match std::fs::read(&stats) {
            Ok(b) => {
                let r: ScanRecord = serde_json::from_slice(&b)
                    .with_context(|| format!("{}: not a stats file", stats.display()))?;
                records.insert((seq.name.clone(), idx), r);
            }
            Err(_) => todo.push((s, p)),
        }
    }
    let skipped = records.len();
    let jobs = opts
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    // Up to 16 consecutive scans per chunk, fewer when that would leave workers idle.
    let chunk_len = (todo.len() / (2 * jobs)).clamp(1, 16);
    let mut chunks: Vec<Vec<(usize, usize)>> = Vec::new();
    for item in &todo {
        match chunks.last_mut() {
            Some(c)
                if c.len() < chunk_len
                    && c.last().is_some_and(|l| l.0 == item.0 && l.1 + 1 == item.1) =>
            {
                c.push(*item)
            }
            _ => chunks.push(vec![*item]),
        }
    }

    let lut: Option<SharedLut> = match opts.mode {
        Mode::Polar if !todo.is_empty() => Some(build_lut(gridcore::PolarConfig::default())?),
        _ => None,
    };
    let config = MapperConfig::default().with_height_offset(opts.height_offset);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build()?;
    progress.start("scans", todo.len() as u64);
    let start = std::time::Instant::now();
    let computed = pool.install(|| {
        chunks
            .par_iter()
            .map_init(
                || -> Result<Worker> {
                    Ok(Worker {
                        mapper: Mapper::with_lut(opts.mode, config, lut.clone())?,
                        gt: GtBuilder::new(map.clone(), opts.max_range)?,
                        cache: ScanCache::default(),
                        cache_seq: None,
                        grid: vec![0u8; CELLS],
                    })
                },
                |worker, chunk| -> Result<Vec<ScanRecord>> {
                    let w = worker.as_mut().map_err(|e| anyhow::anyhow!("{e:#}"))?;
                    let mut out = Vec::with_capacity(chunk.len());
                    for &(s, p) in chunk {
                        if w.cache_seq != Some(s) {
                            w.cache = ScanCache::default();
                            w.cache_seq = Some(s);
                        }
                        out.push(process(opts, &settings, &seqs[s], p, w)?);
                        progress.step();
                    }
                    Ok(out)
                },
            )
            .collect::<Result<Vec<Vec<ScanRecord>>>>()
    });
    progress.finish();
    let computed: Vec<ScanRecord> = computed?.into_iter().flatten().collect();
    let seconds = start.elapsed().as_secs_f64();
    let n_computed = computed.len();
    for r in computed {
        records.insert((r.sequence.clone(), r.scan), r);
    }

    let manifest = Manifest {
        settings: settings.clone(),
        scans: records.into_values().collect(),
    };
    let shard_file = opts
        .out
        .join("manifests")
        .join(format!("shard-{k}-of-{n}.json"));
    write_json(&shard_file, &manifest)?;
    let merged = merge_manifests(&opts.out, &settings)?;
    write_json(&opts.out.join("manifest.json"), &merged)?;
    Ok(DatasetSummary {
        computed: n_computed,
        skipped,
        seconds,
        merged,
        removed_temp_files,
    })
}

fn process(
    opts: &DatasetOptions,
    settings: &Settings,
    seq: &Sequence,
    p: usize,
    w: &mut Worker,
) -> Result<ScanRecord> {
    let files = &seq.scans[p];
    let idx = files.index;
    let ext = settings.array_format().ext();
    let labelled: Option<std::sync::Arc<LabelledScan>> = match files.labels {
        Some(_) => Some(w.cache.get(seq, p)?),
        None => None,
    };
    let own_bytes;
    let bytes: &[u8] = match &labelled {
        Some(s) => &s.bytes,
        None => {
            own_bytes = crate::io::read_scan_bytes(&files.velodyne)?;
            &own_bytes
        }
    };
    let points = gridcore::StridedPoints::from_kitti_bytes(bytes)
        .with_context(|| format!("{}: not a KITTI scan", files.velodyne.display()))?;
    let stats = w
        .mapper
        .compute(&points)
        .with_context(|| format!("{}", files.velodyne.display()))?;
    let layers = w.mapper.layers();
    write_npy_f32(
        &file(&opts.out, &seq.name, "layers", idx, ext),
        &[LAYER_COUNT as u64, ROWS as u64, COLS as u64],
        layers.as_slice(),
    )?;
    let shape = [ROWS as u64, COLS as u64];
    let png_dir = scan_dir(&opts.out, &seq.name, "png");
    let beside = Some((
        Layer::MaxDetectedHeight,
        layers.layer(Layer::MaxDetectedHeight),
        opts.height_offset,
    ));
    let mut record = ScanRecord {
        sequence: seq.name.clone(),
        scan: idx,
        points: stats.points,
        used: stats.used,
        outside_grid: stats.outside_grid,
        skipped_non_finite: stats.skipped_non_finite,
        sparse_cells: None,
        dense_cells: None,
        aggregated_scans: None,
    };
    if let Some(scan) = &labelled {
        w.gt.sparse(scan, &mut w.grid)?;
        write_npy_u8(
            &file(&opts.out, &seq.name, "sparse_gt", idx, ext),
            &shape,
            &w.grid,
        )?;
        record.sparse_cells = Some(histogram(&w.grid));
        if opts.png {
            let title = format!("sparse ground truth - sequence {} scan {idx:06}", seq.name);
            crate::render::write_semantic_png(
                &png_dir.join(format!("{idx:06}_sparse_gt.png")),
                &w.grid,
                beside,
                &title,
            )?;
        }
        if opts.dense {
            let d = w.gt.dense(seq, p, &mut w.cache, &mut w.grid)?;
            write_npy_u8(
                &file(&opts.out, &seq.name, "dense_gt", idx, ext),
                &shape,
                &w.grid,
            )?;
            record.dense_cells = Some(histogram(&w.grid));
            record.aggregated_scans = Some(d.aggregated);
            if opts.png {
                let title = format!(
                    "dense ground truth ({} scans) - sequence {} scan {idx:06}",
                    d.aggregated, seq.name
                );
                crate::render::write_semantic_png(
                    &png_dir.join(format!("{idx:06}_dense_gt.png")),
                    &w.grid,
                    beside,
                    &title,
                )?;
            }
        }
    }
    if opts.png {
        let sub = format!("- {} {idx:06} ({})", seq.name, opts.mode.name());
        crate::render::write_layer_pngs(
            &png_dir,
            &format!("{idx:06}"),
            &layers,
            opts.height_offset,
            &sub,
        )?;
    }
    // Last: the stats file marks the scan done.
    write_json(&file(&opts.out, &seq.name, "stats", idx, "json"), &record)?;
    Ok(record)
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    write_atomic(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value)?;
        w.write_all(b"\n")?;
        Ok(())
    })
}

fn check_settings(out: &Path, settings: &Settings) -> Result<()> {
    let path = out.join("settings.json");
    match std::fs::read(&path) {
        Ok(b) => {
            let old: Settings = serde_json::from_slice(&b)
                .with_context(|| format!("{}: not a settings file", path.display()))?;
            if &old != settings {
                bail!(
                    "{}: this output was generated with other settings ({}); use another output directory",
                    path.display(),
                    serde_json::to_string(&old)?
                );
            }
            Ok(())
        }
        Err(_) => write_json(&path, settings),
    }
}

/// Merges every shard manifest in `out/manifests`; all must have `settings`.
pub fn merge_manifests(out: &Path, settings: &Settings) -> Result<Manifest> {
    let dir = out.join("manifests");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("{}: cannot list manifests", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    let mut scans: BTreeMap<(String, usize), ScanRecord> = BTreeMap::new();
    for f in files {
        let m: Manifest = serde_json::from_slice(
            &std::fs::read(&f).with_context(|| format!("{}: cannot read", f.display()))?,
        )
        .with_context(|| format!("{}: not a manifest", f.display()))?;
        if &m.settings != settings {
            bail!(
                "{}: shard generated with other settings; cannot merge",
                f.display()
            );
        }
        for r in m.scans {
            scans.insert((r.sequence.clone(), r.scan), r);
        }
    }
    Ok(Manifest {
        settings: settings.clone(),
        scans: scans.into_values().collect(),
    })
}

/// Sums the class histograms of a manifest: (sparse, dense, scans with sparse ground truth).
pub fn label_distribution(m: &Manifest) -> (ClassHistogram, Option<ClassHistogram>, usize) {
    let mut sparse = [0u64; gridcore::CLASSES + 1];
    let mut dense = [0u64; gridcore::CLASSES + 1];
    let mut n = 0;
    let mut any_dense = false;
    for r in &m.scans {
        if let Some(h) = &r.sparse_cells {
            n += 1;
            sparse.iter_mut().zip(h).for_each(|(a, b)| *a += b);
        }
        if let Some(h) = &r.dense_cells {
            any_dense = true;
            dense.iter_mut().zip(h).for_each(|(a, b)| *a += b);
        }
    }
    (sparse, any_dense.then_some(dense), n)
}
