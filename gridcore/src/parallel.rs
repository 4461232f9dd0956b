//! One scan computed in parts that may run at the same time, with layers bit-identical to the
//! single-threaded [`GridMapper::compute_exact`] / [`GridMapper::compute_polar`].
//!
//! gridcore starts no thread: the caller hands it a [`Parallel`] (e.g. rayon's `par_iter_mut`
//! over the tasks, or scoped threads), and gridcore gives it a slice of [`Task`]s per phase,
//! each holding disjoint parts of the caller's buffers (no locks; one flag, below):
//!
//! - exact mode: (1) `parts` tasks, each the rays of its share of the points into dense planes
//!   of its own (the mapper's for the first, `extra` storage for the others); the first also
//!   computes the sparse layers and statistics of all points, and takes fewer rays for it. The
//!   points are dealt out by chunks of 256 consecutive points, chunk `c` to run `c % 64` and
//!   each part a range of runs, so that every part has rays from the whole scan (a scan stored
//!   ring by ring has its long rays in some rings) and neighbouring rays stay together.
//!   (2) the other parts' planes merged into the first, by bands of cells.
//! - polar mode: (1) all rays and the suffix pass (one task, into the polar grid's plane,
//!   which it clears first) beside the sparse layers (one task); (2) the remap, by bands of
//!   cells. Splitting the rays would add a merge of bin planes. Instead the ray task goes on to
//!   remap cells, a few table groups at a time from the first, until the sparse task says it
//!   has finished (a flag between the two tasks of the phase, its one shared value: which cells
//!   the first phase remaps changes no value, so the flag's timing cannot change the layers).
//!   The ray task comes first, so that an executor that starts the tasks in order starts the
//!   longer chain (rays, suffix pass, remap) on time. Phase 2 remaps the rest, by `4 * parts`
//!   bands (at most [`MAX_PARTS`]) of shrinking work (table entries and cells; see
//!   `PolarLut::remap_bands`); an executor that starts the tasks in order as its threads get
//!   free (semgrid's and the C ABI's do) starts the smallest last.
//!
//! Why the result equals the single-threaded one bit for bit: a ray's contributions are whole
//! counts (exact in `f32` far beyond any scan) and minima, and neither depends on the order
//! in which rays arrive; the one order-dependent sum (the intensities) stays in one task. The
//! height offset is taken as `offset + 0.0`, so that no height is `-0.0` and the minimum of
//! `+0.0` and `-0.0` cannot depend on order either.

#[cfg(target_arch = "x86_64")]
use crate::exact::exact_rays_in_passes_avx2;
use crate::exact::{exact_rays_in_passes, POINTS_PER_PASS};
use crate::geometry::CELLS;
use crate::layers::ScanStats;
use crate::mapper::{GridMapper, Scan};
use crate::points::StridedPoints;
use crate::polar::{
    add_scan, remap_cells, Parts, PolarConfig, PolarGrid, PolarLut, Tables, GROUP_CELLS,
};
#[cfg(target_arch = "x86_64")]
use crate::polar::{add_scan_avx2, remap_cells_avx2};
use crate::sparse::Sparse;
use crate::{Error, Mode};
use core::ops::Range;
use core::sync::atomic::{AtomicBool, Ordering};

/// Table groups that the polar ray task remaps between two looks at the sparse task's flag in
/// phase 1 (1024 cells, a few microseconds of work).
const EARLY_STEP: usize = 4;

/// Bands of the polar remap per part in phase 2: more tasks than threads, so that a thread
/// whose bands went faster takes the next one, whatever the first phase left uneven; each
/// smaller than the one before, so that with an executor that starts them in order a thread
/// that ends first waits at most about one small band for the others.
const REMAP_BANDS_PER_PART: usize = 4;

/// Most parts one scan may be split into.
pub const MAX_PARTS: usize = 16;

/// One piece of one phase of a scan computed in parts.
pub trait Task: Send {
    /// Does the work.
    fn run(&mut self);

    /// [`Task::run`] compiled for AVX2 ([`crate::isa`]), where the task has such a copy (the
    /// rays and sparse layers of both modes and the polar remap do, the exact merge not; the
    /// same bits): a [`Parallel`] on x86-64 may call it instead of `run`
    /// where [`avx2_available`](crate::isa::avx2_available) is true, with `unsafe`
    /// (`unsafe { f(task) }`: the CPU must have the features). None by default. An
    /// implementation returns only a function whose one safety requirement is that the CPU
    /// has [`AVX2_FEATURES`](crate::isa::AVX2_FEATURES), and that does what `run` does.
    fn avx2(&self) -> Option<unsafe fn(&mut Self)>
    where
        Self: Sized,
    {
        None
    }
}

/// Runs the tasks of one phase: every task once, in any order, on any threads, and returns
/// when all have run. (Any order gives the same layers; gridcore lists a phase's tasks so
/// that an executor that starts them in order, as its threads get free, ends the phase
/// soonest.)
pub trait Parallel {
    /// Runs every task of `tasks`.
    fn run_tasks<T: Task>(&self, tasks: &mut [T]);
}

/// Runs the tasks one after another on the calling thread.
#[derive(Clone, Copy, Debug, Default)]
pub struct Sequential;

impl Parallel for Sequential {
    fn run_tasks<T: Task>(&self, tasks: &mut [T]) {
        for t in tasks {
            t.run();
        }
    }
}

/// Length in `f32` of the `extra` storage for a scan in `parts` parts in `mode` (`polar`: the
/// polar configuration, checked): in exact mode three planes per part beyond the first (its
/// dense planes and space to sort its points by azimuth); 0 in polar mode (its rays go into
/// the polar grid's one plane) and for `parts <= 1`.
pub fn parallel_extra_len(mode: Mode, parts: usize, polar: PolarConfig) -> Result<usize, Error> {
    if parts > MAX_PARTS {
        return Err(Error::InvalidConfig);
    }
    let per_part = match mode {
        Mode::Exact => EXTRA_PER_PART,
        Mode::Polar => {
            polar.check()?;
            0
        }
    };
    Ok(parts.saturating_sub(1) * per_part)
}

/// The `extra` storage of an exact-mode part beyond the first: its observability and min
/// observed height planes and its space for [`order`](crate::exact::order).
const EXTRA_PER_PART: usize = 3 * CELLS;

/// Values of a polar bin plane.
fn plane_len(cfg: &PolarConfig) -> usize {
    2 * cfg.bins()
}

/// Splits `v` into `n` consecutive parts of nearly equal length (at most [`MAX_PARTS`] and
/// `out.len()`), into `out`; returns the number of parts.
fn bands<'a, T>(v: &'a mut [T], n: usize, out: &mut [&'a mut [T]]) -> usize {
    let n = n.clamp(1, out.len().min(MAX_PARTS));
    let mut sizes = [0usize; MAX_PARTS];
    let len = v.len();
    for (k, size) in sizes[..n].iter_mut().enumerate() {
        *size = len / n + usize::from(k < len % n);
    }
    split_sized(v, &sizes[..n], out);
    n
}

/// Splits `v` into consecutive parts of `sizes` values (the last part takes what is left),
/// into `out`.
fn split_sized<'a, T>(mut v: &'a mut [T], sizes: &[usize], out: &mut [&'a mut [T]]) {
    for (k, (slot, &size)) in out.iter_mut().zip(sizes).enumerate() {
        let at = if k + 1 == sizes.len() {
            v.len()
        } else {
            size.min(v.len())
        };
        let (head, tail) = core::mem::take(&mut v).split_at_mut(at);
        *slot = head;
        v = tail;
    }
}

/// Phase 1: the sparse layers, or the rays of one run of points.
enum ScanTask<'a, E = [u32; 0]> {
    /// The sparse layers of all points (polar mode); then sets the flag `done` (see
    /// [`ScanTask::PolarRays`]).
    Sparse {
        sparse: Sparse<'a>,
        points: StridedPoints<'a>,
        stats: ScanStats,
        done: &'a AtomicBool,
    },
    /// The rays of the chunks of `points` that [`exact_share`] gives this part, into its
    /// planes, which it fills whole, the points sorted by azimuth in `space`; then, when it
    /// holds them, the sparse layers of all points (in this order, as
    /// [`GridMapper::compute_exact`]).
    ExactRays {
        points: StridedPoints<'a>,
        runs: Range<usize>,
        space: RaySpace<'a>,
        obs: &'a mut [f32],
        minh: &'a mut [f32],
        offset: f64,
    },
    /// All rays into the polar grid's plane, then its suffix pass, then the remap of the
    /// cells (`obs`, `minh`: all of them), [`EARLY_STEP`] table groups at a time from the
    /// first, until the sparse task's flag `done` is set (at once, when it was set before the
    /// suffix pass ended) or every cell is remapped; `remapped` counts the groups done. Clears
    /// the plane first (it keeps the last scan's bin values).
    PolarRays {
        points: StridedPoints<'a>,
        bins: &'a mut [f32],
        tables: Tables<'a>,
        height_offset: f32,
        lut: &'a PolarLut<E>,
        obs: &'a mut [f32],
        minh: &'a mut [f32],
        done: &'a AtomicBool,
        remapped: usize,
    },
    Done,
}

/// [`ScanTask`]'s [`Task::run`] and its AVX2 copy: each calls the steps of its own
/// instruction set.
macro_rules! scan_task_steps {
    ($(#[$m:meta])* fn $name:ident($sparse:ident, $exact:ident, $add_scan:ident, $remap:ident)) => {
        $(#[$m])*
        fn $name(&mut self) {
            match self {
                ScanTask::Sparse {
                    sparse,
                    points,
                    stats,
                    done,
                } => {
                    *stats = sparse.$sparse(points);
                    // Relaxed: the flag only tells the ray task to stop remapping; no value
                    // passes through it (the phase's end orders everything else).
                    done.store(true, Ordering::Relaxed);
                }
                ScanTask::ExactRays {
                    points,
                    runs,
                    space,
                    obs,
                    minh,
                    offset,
                } => $exact(*points, runs.clone(), space, obs, minh, *offset),
                ScanTask::PolarRays {
                    points,
                    bins,
                    tables,
                    height_offset,
                    lut,
                    obs,
                    minh,
                    done,
                    remapped,
                } => {
                    $add_scan(bins, tables, points, *height_offset);
                    let step = EARLY_STEP * GROUP_CELLS;
                    let steps = obs.chunks_mut(step).zip(minh.chunks_mut(step));
                    for (o, m) in steps {
                        if done.load(Ordering::Relaxed) {
                            break;
                        }
                        $remap(lut, bins, *remapped, o, m);
                        *remapped += o.len().div_ceil(GROUP_CELLS);
                    }
                }
                ScanTask::Done => {}
            }
        }
    };
}

impl<E: AsRef<[u32]> + Sync> Task for ScanTask<'_, E> {
    scan_task_steps! {
        fn run(compute, exact_part, add_scan, remap_cells)
    }

    #[cfg(target_arch = "x86_64")]
    fn avx2(&self) -> Option<unsafe fn(&mut Self)> {
        Some(Self::run_avx2)
    }
}

impl<E: AsRef<[u32]> + Sync> ScanTask<'_, E> {
    scan_task_steps! {
        /// [`Task::run`] compiled for AVX2 ([`crate::isa`]).
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
        #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
        fn run_avx2(compute_avx2, exact_part_avx2, add_scan_avx2, remap_cells_avx2)
    }
}

/// The work of an exact-mode part ([`ScanTask::ExactRays`]) and its AVX2 copy, each calling
/// the rays and the sparse layers of its own instruction set.
macro_rules! exact_part {
    ($(#[$m:meta])* fn $name:ident($passes:ident, $compute:ident)) => {
        $(#[$m])*
        fn $name(
            points: StridedPoints<'_>,
            runs: Range<usize>,
            space: &mut RaySpace<'_>,
            obs: &mut [f32],
            minh: &mut [f32],
            offset: f64,
        ) {
            let chunks = points.len().div_ceil(RUN_CHUNK);
            let views = (0..chunks)
                .filter(move |c| runs.contains(&(c % RUNS)))
                .map(|c| points.range(c * RUN_CHUNK, (c + 1) * RUN_CHUNK));
            match space {
                RaySpace::Sparse(sparse, stats) => {
                    sparse.with_ray_space(|s| {
                        $passes(views, obs, minh, offset, POINTS_PER_PASS, s)
                    });
                    *stats = sparse.$compute(&points);
                }
                RaySpace::Plane(plane) => {
                    $passes(views, obs, minh, offset, POINTS_PER_PASS, plane);
                }
            }
        }
    };
}

exact_part! {
    /// The rays of the chunks of `points` in `runs` into `obs` and `minh`, and with
    /// [`RaySpace::Sparse`] the sparse layers of all points.
    fn exact_part(exact_rays_in_passes, compute)
}

exact_part! {
    /// [`exact_part()`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    fn exact_part_avx2(exact_rays_in_passes_avx2, compute_avx2)
}

/// Where an exact-mode part sorts its points by azimuth (see [`order`](crate::exact::order)).
enum RaySpace<'a> {
    /// In the sparse layers' counts, which the part then computes (with their statistics).
    Sparse(Sparse<'a>, ScanStats),
    /// In a plane of the `extra` storage.
    Plane(&'a mut [f32; CELLS]),
}

/// Exact mode deals the points out to its parts by chunks of `RUN_CHUNK` consecutive points:
/// chunk `c` belongs to run `c % RUNS`, and each part takes a range of runs. So every part has
/// chunks from the whole scan (a scan stored ring by ring has its long rays in some rings),
/// and neighbouring rays, which cross many of the same cells, stay together.
const RUN_CHUNK: usize = 256;

/// See [`RUN_CHUNK`].
const RUNS: usize = 64;

/// The sparse layers' time in exact mode, in runs: the part that computes them takes this many
/// runs fewer. Alone they take about 3.5 runs' time, but the sparse part slows more than the
/// rays when both run at once, and 7 to 10 runs did best on two threads
/// (`docs/performance-log.md`, "Exact mode's sparse share").
const SPARSE_RUNS: usize = 8;

/// The runs of part `k` of `parts` in exact mode. Part 0 also computes the sparse layers: it
/// takes an even share of runs and sparse layers together, less the sparse layers (no run
/// where they alone take more than a share), and the other parts share the rest evenly.
fn exact_share(k: usize, parts: usize) -> Range<usize> {
    let parts = parts.max(1);
    let first = ((RUNS + SPARSE_RUNS) / parts)
        .saturating_sub(SPARSE_RUNS)
        .min(RUNS);
    let bound = |k: usize| match k {
        0 => 0,
        k if k >= parts => RUNS,
        k => first + (RUNS - first) * (k - 1) / (parts - 1),
    };
    bound(k)..bound(k + 1)
}

/// How a merge combines values.
#[derive(Clone, Copy)]
enum Merge {
    /// Observability: summed.
    Sum,
    /// Min observed height: the minimum.
    Min,
}

/// Phase 2: one band of the other runs' planes merged into the first run's.
struct MergeTask<'a> {
    /// The band of the first run's plane.
    dst: &'a mut [f32],
    /// The same band of each other run's plane (`srcs[..n]`).
    srcs: [&'a [f32]; MAX_PARTS],
    n: usize,
    op: Merge,
}

impl Default for MergeTask<'_> {
    fn default() -> Self {
        Self {
            dst: &mut [],
            srcs: [&[]; MAX_PARTS],
            n: 0,
            op: Merge::Sum,
        }
    }
}

impl Task for MergeTask<'_> {
    fn run(&mut self) {
        for &src in self.srcs.iter().take(self.n) {
            match self.op {
                Merge::Sum => {
                    for (d, &s) in self.dst.iter_mut().zip(src) {
                        *d += s;
                    }
                }
                Merge::Min => {
                    for (d, &s) in self.dst.iter_mut().zip(src) {
                        *d = d.min(s);
                    }
                }
            }
        }
    }
}

/// Phase 2 (exact): merges `sums` into `sum` (summed) and `mins` into `min` (the minimum), one
/// plane per other run, as long as its destination, by `parts` bands of each.
fn merge_runs<P: Parallel>(
    sum: &mut [f32],
    sums: &[&[f32]],
    min: &mut [f32],
    mins: &[&[f32]],
    parts: usize,
    parallel: &P,
) {
    let mut merges: [MergeTask<'_>; 2 * MAX_PARTS] = Default::default();
    let b = merge_tasks(sum, sums, parts, Merge::Sum, &mut merges);
    let (_, rest) = merges.split_at_mut(b);
    let c = merge_tasks(min, mins, parts, Merge::Min, rest);
    parallel.run_tasks(&mut merges[..b + c]);
}

/// Fills `out` with the tasks that merge `srcs` (planes as long as `dst`) into `dst` by `op`,
/// in `parts` bands; returns how many it filled.
fn merge_tasks<'a>(
    dst: &'a mut [f32],
    srcs: &[&'a [f32]],
    parts: usize,
    op: Merge,
    out: &mut [MergeTask<'a>],
) -> usize {
    let mut dsts: [&mut [f32]; MAX_PARTS] = Default::default();
    let b = bands(dst, parts, &mut dsts).min(out.len());
    let mut start = 0;
    for (task, d) in out.iter_mut().zip(dsts.iter_mut()).take(b) {
        let len = d.len();
        for (slot, src) in task.srcs.iter_mut().zip(srcs) {
            *slot = src.get(start..start + len).unwrap_or(&[]);
        }
        task.n = srcs.len().min(MAX_PARTS);
        task.op = op;
        task.dst = core::mem::take(d);
        start += len;
    }
    b
}

/// Phase 2 (polar): the remap of one band of cells.
enum RemapTask<'a, E> {
    Remap {
        lut: &'a PolarLut<E>,
        values: &'a [f32],
        first_group: usize,
        obs: &'a mut [f32],
        minh: &'a mut [f32],
    },
    /// Nothing (an unused slot).
    Done,
}

impl<E: AsRef<[u32]> + Sync> Task for RemapTask<'_, E> {
    fn run(&mut self) {
        match self {
            RemapTask::Remap {
                lut,
                values,
                first_group,
                obs,
                minh,
            } => remap_cells(lut, values, *first_group, obs, minh),
            RemapTask::Done => {}
        }
    }

    #[cfg(target_arch = "x86_64")]
    fn avx2(&self) -> Option<unsafe fn(&mut Self)> {
        Some(Self::run_avx2)
    }
}

impl<E: AsRef<[u32]> + Sync> RemapTask<'_, E> {
    /// [`Task::run`] compiled for AVX2 ([`crate::isa`]).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    fn run_avx2(&mut self) {
        if let RemapTask::Remap {
            lut,
            values,
            first_group,
            obs,
            minh,
        } = self
        {
            remap_cells_avx2(lut, values, *first_group, obs, minh);
        }
    }
}

/// The mapper's storage for one scan in parts.
struct Setup<'a> {
    /// The sparse layers, over the previous scan's touched cells.
    sparse: Sparse<'a>,
    obs: &'a mut [f32],
    minh: &'a mut [f32],
    extra: &'a mut [f32],
    offset: f64,
}

impl<F, U> GridMapper<F, U>
where
    F: AsRef<[f32]> + AsMut<[f32]>,
    U: AsRef<[u32]> + AsMut<[u32]>,
{
    fn setup<'a>(
        &'a mut self,
        extra: &'a mut [f32],
        parts: usize,
        need: usize,
    ) -> Result<Setup<'a>, Error> {
        if parts == 0 || parts > MAX_PARTS {
            return Err(Error::InvalidConfig);
        }
        let extra = extra.get_mut(..need).ok_or(Error::BufferTooShort)?;
        let Scan {
            sparse,
            obs,
            minh,
            offset,
        } = self.scan()?;
        Ok(Setup {
            sparse,
            obs,
            minh,
            extra,
            offset,
        })
    }

    /// Computes all five layers of `points` with exact ray casting, as
    /// [`GridMapper::compute_exact`] does and with the same bits, in `parts` parts (1 to
    /// [`MAX_PARTS`]) run by `parallel`. `extra` holds at least
    /// [`parallel_extra_len`]`(Mode::Exact, parts, _)` values (6 MB per part beyond the first).
    pub fn compute_exact_parallel<P: Parallel>(
        &mut self,
        points: &StridedPoints<'_>,
        extra: &mut [f32],
        parts: usize,
        parallel: &P,
    ) -> Result<ScanStats, Error> {
        let need = parallel_extra_len(Mode::Exact, parts, PolarConfig::default())?;
        let Setup {
            sparse,
            obs,
            minh,
            extra,
            offset,
        } = self.setup(extra, parts, need)?;
        let mut extras = extra.chunks_exact_mut(EXTRA_PER_PART);
        let mut tasks: [ScanTask<'_>; MAX_PARTS] = core::array::from_fn(|_| ScanTask::Done);
        let mut first = Some((obs, minh, sparse));
        for (k, task) in tasks.iter_mut().enumerate().take(parts) {
            let (o, m, space) = match first.take() {
                Some((o, m, sparse)) => (o, m, RaySpace::Sparse(sparse, ScanStats::default())),
                None => {
                    // Always: `extra` holds `parts - 1` whole chunks, each three planes.
                    let Some(e) = extras.next() else { break };
                    let (o, rest) = e.split_at_mut(CELLS);
                    let (m, space) = rest.split_at_mut(CELLS);
                    let Ok(space) = space.try_into() else { break };
                    (o, m, RaySpace::Plane(space))
                }
            };
            *task = ScanTask::ExactRays {
                points: *points,
                runs: exact_share(k, parts),
                space,
                obs: o,
                minh: m,
                offset,
            };
        }
        parallel.run_tasks(&mut tasks[..parts]);
        let mut it = tasks.into_iter();
        let Some(ScanTask::ExactRays {
            obs,
            minh,
            space: RaySpace::Sparse(sparse, stats),
            ..
        }) = it.next()
        else {
            return Err(Error::InvalidConfig);
        };
        // Phase 2: the other runs' planes into the first, band by band.
        let mut obs_srcs: [&[f32]; MAX_PARTS] = [&[]; MAX_PARTS];
        let mut min_srcs: [&[f32]; MAX_PARTS] = [&[]; MAX_PARTS];
        let mut m = 0;
        for task in it.take(parts - 1) {
            if let ScanTask::ExactRays { obs, minh, .. } = task {
                (obs_srcs[m], min_srcs[m]) = (obs, minh);
                m += 1;
            }
        }
        if m > 0 {
            merge_runs(obs, &obs_srcs[..m], minh, &min_srcs[..m], parts, parallel);
        }
        self.touched = sparse.touched();
        Ok(stats)
    }

    /// Computes all five layers of `points`, the dense ones with the polar method, as
    /// [`GridMapper::compute_polar`] does and with the same bits, in `parts` parts (1 to
    /// [`MAX_PARTS`]) run by `parallel`: two tasks, then up to `4 * parts` (see the
    /// [module](self)). `extra` holds at least
    /// [`parallel_extra_len`]`(Mode::Polar, parts, lut.config())` values: none, so it may be
    /// empty (the parameter keeps the two modes' calls alike).
    pub fn compute_polar_parallel<E, B, P>(
        &mut self,
        points: &StridedPoints<'_>,
        lut: &PolarLut<E>,
        grid: &mut PolarGrid<B>,
        extra: &mut [f32],
        parts: usize,
        parallel: &P,
    ) -> Result<ScanStats, Error>
    where
        E: AsRef<[u32]> + Sync,
        B: AsRef<[f32]> + AsMut<[f32]>,
        P: Parallel,
    {
        let config = lut.config();
        if config != grid.config() {
            return Err(Error::LutMismatch);
        }
        lut.check_storage()?;
        grid.check_storage()?;
        let need = parallel_extra_len(Mode::Polar, parts, config)?;
        let height_offset = self.config().height_offset_m + 0.0;
        let Setup {
            sparse, obs, minh, ..
        } = self.setup(extra, parts, need)?;
        let len = plane_len(&config);
        let Parts {
            bins: plane,
            tables,
        } = grid.parts();
        let plane = plane.get_mut(..len).ok_or(Error::BufferTooShort)?;
        // Phase 1: the sparse layers beside the rays, the suffix pass and the remap of the
        // first cells until the sparse layers are done. The ray task first: an executor that
        // starts the tasks in order (the calling thread first, as semgrid's and the C ABI's
        // do) starts it on time, and the phase waits for it; a sparse task that starts late
        // only leaves the ray task more cells to remap.
        let done = AtomicBool::new(false);
        let mut tasks = [
            ScanTask::PolarRays {
                points: *points,
                bins: &mut *plane,
                tables,
                height_offset,
                lut,
                obs,
                minh,
                done: &done,
                remapped: 0,
            },
            ScanTask::Sparse {
                sparse,
                points: *points,
                stats: ScanStats::default(),
                done: &done,
            },
        ];
        parallel.run_tasks(&mut tasks);
        let [ScanTask::PolarRays {
            bins,
            obs,
            minh,
            remapped: early,
            ..
        }, ScanTask::Sparse { sparse, stats, .. }] = tasks
        else {
            return Err(Error::InvalidConfig);
        };
        let touched = sparse.touched();
        let (_, obs) = obs.split_at_mut((early * GROUP_CELLS).min(obs.len()));
        let (_, minh) = minh.split_at_mut((early * GROUP_CELLS).min(minh.len()));
        // Phase 2: the remap by bands of cells.
        let values = &*bins;
        {
            let mut obs_bands: [&mut [f32]; MAX_PARTS] = Default::default();
            let mut min_bands: [&mut [f32]; MAX_PARTS] = Default::default();
            // Bands of whole groups of the table, of shrinking work.
            let b = (REMAP_BANDS_PER_PART * parts).clamp(1, MAX_PARTS);
            let mut sizes = [0usize; MAX_PARTS];
            lut.remap_bands(early, obs.len(), &mut sizes[..b]);
            split_sized(obs, &sizes[..b], &mut obs_bands);
            split_sized(minh, &sizes[..b], &mut min_bands);
            let mut remaps: [RemapTask<'_, E>; MAX_PARTS] =
                core::array::from_fn(|_| RemapTask::Done);
            let mut first_group = early;
            for ((task, o), m) in remaps
                .iter_mut()
                .zip(obs_bands.iter_mut())
                .zip(min_bands.iter_mut())
                .take(b)
            {
                let l = o.len();
                *task = RemapTask::Remap {
                    lut,
                    values,
                    first_group,
                    obs: core::mem::take(o),
                    minh: core::mem::take(m),
                };
                first_group += l / GROUP_CELLS;
            }
            parallel.run_tasks(&mut remaps[..b]);
        }
        self.touched = touched;
        Ok(stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec::Vec;

    #[test]
    fn exact_shares_cover_every_run_once_and_balance_the_sparse_layers() {
        for parts in 1..=MAX_PARTS {
            let shares: Vec<_> = (0..parts).map(|k| exact_share(k, parts)).collect();
            assert_eq!(shares[0].start, 0, "{parts} parts");
            assert_eq!(shares[parts - 1].end, RUNS, "{parts} parts");
            for w in shares.windows(2) {
                assert_eq!(w[0].end, w[1].start, "{parts} parts: {shares:?}");
            }
            // Even shares of runs and sparse layers together: the other parts within one run
            // of each other, and the first within one run of them too, unless the sparse
            // layers alone take as much as their share (then it has no run).
            let load = |k: usize| shares[k].len() + if k == 0 { SPARSE_RUNS } else { 0 };
            let others = (1..parts).map(load);
            let lo = others.clone().min().unwrap_or(load(0));
            let hi = others.max().unwrap_or(load(0));
            assert!(hi - lo <= 1, "{parts} parts: {shares:?}");
            if shares[0].is_empty() && parts > 1 {
                assert!(SPARSE_RUNS + 1 >= hi, "{parts} parts: {shares:?}");
            } else {
                assert!(
                    load(0) + 1 >= hi && load(0) <= lo + 1,
                    "{parts} parts: {shares:?}"
                );
            }
        }
    }
}
