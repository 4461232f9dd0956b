//! One scan computed in parts that may run at the same time, with layers bit-identical to the
//! single-threaded [`GridMapper::compute_exact`] / [`GridMapper::compute_polar`].
//!
//! gridcore starts no thread: the caller hands it a [`Parallel`] (e.g. rayon's `par_iter_mut`
//! over the tasks, or scoped threads), and gridcore gives it a slice of [`Task`]s per phase,
//! each holding disjoint parts of the caller's buffers (no locks, no atomics):
//!
//! - exact mode: (1) `parts` tasks, each the rays of its share of the points into dense planes
//!   of its own (the mapper's for the first, `extra` storage for the others); the first also
//!   computes the sparse layers and statistics of all points, and takes fewer rays for it. The
//!   points are dealt out by chunks of 256 consecutive points, chunk `c` to run `c % 64` and
//!   each part a range of runs, so that every part has rays from the whole scan (a scan stored
//!   ring by ring has its long rays in some rings) and neighbouring rays stay together.
//!   (2) the other parts' planes merged into the first, by bands of cells.
//! - polar mode: (1) the sparse layers (one task) beside all rays and the suffix pass (one task,
//!   into the polar grid's plane, which it clears first); (2) the remap, by bands of
//!   cells. The rays and the suffix pass take less time than the sparse layers, so the first
//!   phase would not end sooner with the rays split too, and a split would add a merge of bin
//!   planes. Instead, when `parts > 1`, the ray task goes on to remap the first third of the
//!   cells in phase 1, and phase 2 remaps the rest, by `4 * parts` bands (at most
//!   [`MAX_PARTS`]) that the threads take as they get free.
//!
//! Why the result equals the single-threaded one bit for bit: a ray's contributions are whole
//! counts (exact in `f32` far beyond any scan) and minima, and neither depends on the order
//! in which rays arrive; the one order-dependent sum (the intensities) stays in one task. The
//! height offset is taken as `offset + 0.0`, so that no height is `-0.0` and the minimum of
//! `+0.0` and `-0.0` cannot depend on order either.

use crate::exact::trace;
use crate::geometry::CELLS;
use crate::layers::ScanStats;
use crate::mapper::{GridMapper, Scan, Sparse};
use crate::order::{self, Word};
use crate::points::StridedPoints;
use crate::polar::{
    add_scan, remap_cells, Parts, PolarConfig, PolarGrid, PolarLut, Tables, GROUP_CELLS,
};
use crate::{Error, Mode};
use core::ops::Range;

/// The share of the remap's table groups that the polar ray task does in phase 1 when a scan
/// is split (numerator, denominator), to fill the time the sparse layers take longer. How much
/// longer depends on the CPU and on the code: on a VM with AVX-512, in the native build, the
/// sparse layers took about 1.2 ms and the rays and the suffix pass about 0.7 ms of a 3.9 ms
/// scan, the remap 1.8 ms, and a quarter of the remap filled most of the difference. On a Zen
/// 2 VM (AVX2), where the ray task also slows more than the sparse one when both run at once,
/// a sixth did best until the suffix pass was vectorised; since, the rays and the suffix pass
/// take about half of the sparse layers' time there, and a third does best (two threads,
/// fifteen interleaved rounds, medians: 3.44 / 3.31 / 3.21 / 3.18 ms native and 3.85 / 3.70 /
/// 3.65 / 3.70 ms default for a sixth, a quarter, a third and two fifths).
const EARLY_REMAP: (usize, usize) = (1, 3);

/// Bands of the polar remap per part in phase 2: more tasks than threads, so that a thread
/// whose bands went faster takes the next one, whatever the first phase left uneven.
const REMAP_BANDS_PER_PART: usize = 4;

/// Most parts one scan may be split into.
pub const MAX_PARTS: usize = 16;

/// One piece of one phase of a scan computed in parts.
pub trait Task: Send {
    /// Does the work.
    fn run(&mut self);
}

/// Runs the tasks of one phase: every task once, in any order, on any threads, and returns
/// when all have run.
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
/// observed height planes and its space for [`order`].
const EXTRA_PER_PART: usize = 3 * CELLS;

/// Values of a polar bin plane.
fn plane_len(cfg: &PolarConfig) -> usize {
    2 * cfg.bins()
}

/// Splits `v` into `n` consecutive parts of nearly equal length, each a multiple of `align`
/// values (but the last), into `out`; returns the number of parts.
fn bands<'a, T>(mut v: &'a mut [T], n: usize, align: usize, out: &mut [&'a mut [T]]) -> usize {
    let n = n.clamp(1, out.len());
    let units = v.len() / align;
    for (k, slot) in out.iter_mut().take(n).enumerate() {
        let len = if k + 1 == n {
            v.len()
        } else {
            (units / n + usize::from(k < units % n)) * align
        };
        let at = len.min(v.len());
        let (head, tail) = core::mem::take(&mut v).split_at_mut(at);
        *slot = head;
        v = tail;
    }
    n
}

/// Phase 1: the sparse layers, or the rays of one run of points.
enum ScanTask<'a, E = [u32; 0]> {
    Sparse {
        sparse: Sparse<'a>,
        points: StridedPoints<'a>,
        stats: ScanStats,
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
    /// All rays into the polar grid's plane, then its suffix pass, then the remap of the first
    /// band of cells (`obs`, `minh`: whole table groups; empty on one thread). Clears the plane
    /// first (it keeps the last scan's bin values).
    PolarRays {
        points: StridedPoints<'a>,
        bins: &'a mut [f32],
        tables: Tables<'a>,
        height_offset: f32,
        lut: &'a PolarLut<E>,
        obs: &'a mut [f32],
        minh: &'a mut [f32],
    },
    Done,
}

impl<E: AsRef<[u32]> + Sync> Task for ScanTask<'_, E> {
    fn run(&mut self) {
        match self {
            ScanTask::Sparse {
                sparse,
                points,
                stats,
            } => *stats = sparse.compute(points),
            ScanTask::ExactRays {
                points,
                runs,
                space,
                obs,
                minh,
                offset,
            } => {
                let points = *points;
                let chunks = points.len().div_ceil(RUN_CHUNK);
                let runs = runs.clone();
                let views = (0..chunks)
                    .filter(move |c| runs.contains(&(c % RUNS)))
                    .map(|c| points.range(c * RUN_CHUNK, (c + 1) * RUN_CHUNK));
                let offset = *offset;
                match space {
                    RaySpace::Sparse(sparse, stats) => {
                        sparse.with_ray_space(|s| {
                            exact_rays_in_passes(views, obs, minh, offset, POINTS_PER_PASS, s)
                        });
                        *stats = sparse.compute(&points);
                    }
                    RaySpace::Plane(plane) => {
                        exact_rays_in_passes(views, obs, minh, offset, POINTS_PER_PASS, plane);
                    }
                }
            }
            ScanTask::PolarRays {
                points,
                bins,
                tables,
                height_offset,
                lut,
                obs,
                minh,
            } => {
                add_scan(bins, tables, points, *height_offset);
                if !obs.is_empty() {
                    remap_cells(lut, bins, 0, obs, minh);
                }
            }
            ScanTask::Done => {}
        }
    }
}

/// Where an exact-mode part sorts its points by azimuth (see [`order`]).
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
/// runs fewer. Alone, they take 2.3 ms beside 42 ms of rays for the shared KITTI scan on a Zen
/// 2 VM (3.5 runs of 64); on two threads, the best share there was 7 to 10 runs (two threads
/// against one, default build: 1.71x with 0 runs, 1.78x with 4, 1.84x with 7, 1.83x with 10,
/// 1.71x with 13, in one interleaved run), so the sparse part slows more when both run.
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

/// Where a transmission count stops: the observability plane used to sum 1.0 per ray in f32,
/// which stops at 2^24 (2^24 + 1 rounds to 2^24); counted in integers, a count is that sum.
const MAX_COUNT: u32 = 1 << 24;

/// A count, stopped at [`MAX_COUNT`].
#[inline(always)]
fn saturated(count: u32) -> u32 {
    count.min(MAX_COUNT)
}

/// At most this many points' rays between two saturations of the counts at [`MAX_COUNT`], so
/// that no count wraps (2^31 + 2^24 < 2^32).
const POINTS_PER_PASS: usize = 1 << 31;

/// The rays of the finite points of `points` into the exact dense planes `obs` and `minh`,
/// whatever they held: as [`GridMapper::compute_exact`] computes them. `space` takes the
/// points sorted by azimuth; returns how many of its leading values were written.
pub(crate) fn exact_rays(
    points: &StridedPoints<'_>,
    obs: &mut [f32],
    minh: &mut [f32],
    offset: f64,
    space: &mut [u32; CELLS],
) -> usize {
    exact_rays_in_passes(
        core::iter::once(*points),
        obs,
        minh,
        offset,
        POINTS_PER_PASS,
        space,
    )
}

/// [`exact_rays`] for the points of all `views`, at most `per_pass` points (at least one)
/// between two saturations of the counts; returns how many leading values of `space` it
/// wrote.
///
/// The rays go in blocks of at most [`order::capacity`]`(CELLS)` points (165,801), each sorted
/// by azimuth into `space` first ([`order`]): the views' points in order, as many whole views
/// (or pieces of one) as fit.
///
/// While the rays are added, the observability plane holds each cell's count as the bits of a
/// `u32` (an integer increment is one instruction, against a load, an addition and a store);
/// the last pass over the planes turns the counts into floats.
fn exact_rays_in_passes<'p, W: Word>(
    views: impl Iterator<Item = StridedPoints<'p>> + Clone,
    obs: &mut [f32],
    minh: &mut [f32],
    offset: f64,
    per_pass: usize,
    space: &mut [W; CELLS],
) -> usize {
    // One length for both, so that one bounds check per cell covers both.
    let n = obs.len().min(minh.len());
    let (Some(obs), Some(minh)) = (obs.get_mut(..n), minh.get_mut(..n)) else {
        return 0;
    };
    // The minimum starts at +inf rather than NaN, so that it takes a plain comparison (no
    // height is NaN: finite points and offset); a cell that no ray passed gets its NaN at the
    // end, from its count. A count of 0 is the bits of 0.0.
    obs.fill(0.0);
    minh.fill(f32::INFINITY);
    let per_pass = per_pass.max(1);
    // At least 1: CELLS is far above SECTORS.
    let block = order::capacity(CELLS).min(per_pass);
    // The views in pieces of at most a block.
    let mut pieces = views.flat_map(move |v| {
        (0..v.len().div_ceil(block)).map(move |k| v.range(k * block, (k + 1) * block))
    });
    // Points whose rays were added since the counts were last saturated (at most `per_pass`).
    let mut since = 0usize;
    let mut written = 0usize;
    loop {
        // The next block: as many pieces as fit (at least one, each non-empty).
        let (mut len, mut k) = (0usize, 0usize);
        for p in pieces.clone() {
            if len + p.len() > block {
                break;
            }
            len += p.len();
            k += 1;
        }
        if k == 0 {
            break;
        }
        if since + len > per_pass {
            for o in obs.iter_mut() {
                *o = f32::from_bits(saturated(o.to_bits()));
            }
            since = 0;
        }
        since += len;
        let sorted = order::by_azimuth(pieces.clone().take(k), space);
        written = written.max(order::SECTORS + sorted.len());
        cast(sorted.as_chunks::<3>().0, obs, minh, offset);
        pieces.nth(k - 1);
    }
    for (m, o) in minh.iter_mut().zip(obs.iter_mut()) {
        let count = o.to_bits();
        // Exact: the count is at most 2^24.
        *o = saturated(count) as f32;
        if count == 0 {
            *m = f32::NAN;
        }
    }
    written
}

/// Adds the rays to the points of `rays` (x, y, z, as bits) to the planes. Not inlined:
/// inlined where the planes' length is a constant (the mapper's split storage), the walk
/// compiled to as many instructions, with other registers and addressing, and took about 7 %
/// longer in the native build on a Zen 2 VM (46.7 against 43.5 ms for the shared KITTI scan,
/// eleven interleaved rounds).
#[inline(never)]
fn cast<W: Word>(rays: &[[W; 3]], obs: &mut [f32], minh: &mut [f32], offset: f64) {
    // One length for both, so that one bounds check per cell covers both.
    let n = obs.len().min(minh.len());
    let (Some(obs), Some(minh)) = (obs.get_mut(..n), minh.get_mut(..n)) else {
        return;
    };
    let xyz = |r: &[W; 3]| r.map(|v| f32::from_bits(v.to_u32()));
    // Heights relative to the sensor (offset 0, the default) skip the addition.
    if offset == 0.0 {
        for [x, y, z] in rays.iter().map(xyz) {
            ray::<true>(x, y, z, obs, minh, offset);
        }
    } else {
        for [x, y, z] in rays.iter().map(xyz) {
            ray::<false>(x, y, z, obs, minh, offset);
        }
    }
}

/// Adds the ray from the sensor to `(x, y, z)`: one transmission and its lowest height in every
/// cell it passes. `ZERO_OFFSET` where `offset` is 0.0: then the height is `z * t` rounded to
/// f32, without adding the offset, and the same bits. (`offset + p` differs from `p` only
/// for `p = -0.0`, which does not occur: `z + 0.0` is never -0.0, and going down, the parameter
/// is a cell's exit, above 0, whose product with an f32 is never too small for an f64.)
#[inline(always)]
fn ray<const ZERO_OFFSET: bool>(
    x: f32,
    y: f32,
    z: f32,
    obs: &mut [f32],
    minh: &mut [f32],
    offset: f64,
) {
    let zf = f64::from(z) + 0.0;
    let mut add = move |i: usize, t: f64| {
        let p = zf * t;
        let h = if ZERO_OFFSET { p } else { offset + p } as f32;
        if let (Some(o), Some(m)) = (obs.get_mut(i), minh.get_mut(i)) {
            *o = f32::from_bits(o.to_bits().wrapping_add(1));
            // A select, not a conditional store (which cells a ray lowers is data).
            let kept = *m;
            *m = if h < kept { h } else { kept };
        }
    };
    // The lowest height in a cell: at its exit going down, at its entry otherwise (one
    // traversal per case, so that neither tests the sign per cell).
    if zf < 0.0 {
        trace(x, y, |i, _, t_exit| add(i, t_exit));
    } else {
        trace(x, y, |i, t_entry, _| add(i, t_entry));
    }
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
    let b = bands(dst, parts, 1, &mut dsts).min(out.len());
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
        // Phase 1: the sparse layers beside the rays, the suffix pass and, on more than one
        // thread, the remap of the first cells, which fill the time the sparse layers take
        // longer.
        let groups = obs.len() / GROUP_CELLS;
        let early = if parts > 1 {
            groups * EARLY_REMAP.0 / EARLY_REMAP.1
        } else {
            0
        };
        let (early_obs, obs) = obs.split_at_mut((early * GROUP_CELLS).min(obs.len()));
        let (early_minh, minh) = minh.split_at_mut(early_obs.len().min(minh.len()));
        let mut tasks = [
            ScanTask::Sparse {
                sparse,
                points: *points,
                stats: ScanStats::default(),
            },
            ScanTask::PolarRays {
                points: *points,
                bins: &mut *plane,
                tables,
                height_offset,
                lut,
                obs: early_obs,
                minh: early_minh,
            },
        ];
        parallel.run_tasks(&mut tasks);
        let [ScanTask::Sparse { sparse, stats, .. }, _] = tasks else {
            return Err(Error::InvalidConfig);
        };
        let touched = sparse.touched();
        // Phase 2: the remap by bands of cells.
        let values = &*plane;
        {
            let mut obs_bands: [&mut [f32]; MAX_PARTS] = Default::default();
            let mut min_bands: [&mut [f32]; MAX_PARTS] = Default::default();
            // Bands of whole groups of the table.
            let n = (REMAP_BANDS_PER_PART * parts).min(MAX_PARTS);
            let b = bands(obs, n, GROUP_CELLS, &mut obs_bands);
            bands(minh, n, GROUP_CELLS, &mut min_bands);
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
    use crate::geometry::CELLS;
    use std::{format, vec, vec::Vec};

    #[test]
    fn a_zero_offset_skips_the_addition_with_the_same_bits() {
        // Rays down, up and level, to points with z of both zeros and of the smallest f32
        // magnitudes, inside the grid and beyond it: without the addition of the offset 0.0,
        // the planes must be those of the general path with that offset, bit for bit.
        let zs = [
            -0.0f32,
            0.0,
            f32::from_bits(1),
            -f32::from_bits(1),
            f32::MIN_POSITIVE,
            -1.7,
            2.5,
        ];
        let ends = [(3.0f32, 1.0f32), (-20.0, 7.3), (0.05, -0.02), (1.0e6, -3.0)];
        // One ray at a time, so that no other ray's lower height hides a difference.
        let planes = |zero: bool, x: f32, y: f32, z: f32| {
            let (mut obs, mut minh) = (vec![0.0f32; CELLS], vec![f32::INFINITY; CELLS]);
            if zero {
                ray::<true>(x, y, z, &mut obs, &mut minh, 0.0);
            } else {
                ray::<false>(x, y, z, &mut obs, &mut minh, 0.0);
            }
            let bits = |v: &[f32]| v.iter().map(|h| h.to_bits()).collect::<Vec<_>>();
            (bits(&obs), bits(&minh))
        };
        for &(x, y) in &ends {
            for &z in &zs {
                let (zero, general) = (planes(true, x, y, z), planes(false, x, y, z));
                assert!(
                    zero.0 == general.0,
                    "counts of the ray to ({x}, {y}, {z:e})"
                );
                assert!(
                    zero.1 == general.1,
                    "heights of the ray to ({x}, {y}, {z:e})"
                );
            }
        }
        // Not vacuous: a ray up to z = -0.0 has the height +0.0 at the sensor (its entry), which
        // `z * t` alone would give as -0.0.
        let (_, minh) = planes(true, 3.0, 1.0, -0.0);
        assert_eq!(
            minh[crate::geometry::SENSOR_CELL.linear()],
            0.0f32.to_bits()
        );
    }

    #[test]
    fn a_count_is_the_f32_sum_of_ones_it_replaces() {
        let checked = [
            0u32,
            1,
            2,
            1000,
            MAX_COUNT - 1,
            MAX_COUNT,
            MAX_COUNT + 1,
            MAX_COUNT + 3,
        ];
        let mut sum = 0.0f32;
        let mut n = 0u32;
        for &c in &checked {
            while n < c {
                sum += 1.0;
                n += 1;
            }
            assert_eq!((saturated(c) as f32).to_bits(), sum.to_bits(), "count {c}");
        }
        assert_eq!(saturated(u32::MAX), MAX_COUNT);
    }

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

    /// Asserts that `obs` and `minh` hold the bits of the rays of `points` (offset 0.25) added
    /// one by one in the scan's order, with no sort and no blocks.
    fn assert_same_as_in_order(points: &StridedPoints<'_>, obs: &[f32], minh: &[f32]) {
        let mut counts = vec![0.0f32; CELLS];
        let mut m = vec![f32::INFINITY; CELLS];
        for p in points.iter().filter(|p| p.is_finite()) {
            ray::<false>(p.x, p.y, p.z, &mut counts, &mut m, 0.25);
        }
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (c, h) in counts.iter_mut().zip(m.iter_mut()) {
            if c.to_bits() == 0 {
                *h = f32::NAN;
            }
            *c = c.to_bits() as f32;
        }
        assert_eq!(
            bits(obs),
            bits(&counts),
            "observability against the rays in order"
        );
        assert_eq!(
            bits(minh),
            bits(&m),
            "min observed height against the rays in order"
        );
    }

    #[test]
    fn a_scan_of_several_blocks_gives_the_planes_of_its_rays_in_order() {
        // 400,000 points, most in the sensor's cell (their rays cross none, so the test stays
        // quick), every 997th a ray of some length and direction: three blocks of the sort.
        let block = order::capacity(CELLS);
        let n = 400_000;
        assert!(n > 2 * block);
        let mut bytes = Vec::new();
        for k in 0..n {
            let (x, y, z) = if k % 997 == 0 {
                let a = k as f32 * 0.0137;
                let r = 5.0 + (k % 7) as f32 * 6.0;
                (r * libm::cosf(a), r * libm::sinf(a), -1.0 + (k % 3) as f32)
            } else {
                (0.01, -0.02, 0.5)
            };
            for v in [x, y, z, 0.5] {
                bytes.extend_from_slice(&v.to_ne_bytes());
            }
        }
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        let (mut obs, mut minh) = (vec![7.0f32; CELLS], vec![-3.0f32; CELLS]);
        let mut space: Box<[u32; CELLS]> = vec![9; CELLS].try_into().unwrap();
        let written = exact_rays(&points, &mut obs, &mut minh, 0.25, &mut space);
        assert_eq!(written, order::SECTORS + 3 * block);
        assert_same_as_in_order(&points, &obs, &minh);
    }

    #[test]
    fn views_and_passes_of_any_length_give_the_same_planes() {
        // Rays in every direction, some points outside the grid, some not finite, several
        // through the same cells; then the same scan in passes of 1, 2, 7 and 250 points, and
        // in views of 9 points and of 1, with passes longer and shorter than the views.
        let mut bytes = Vec::new();
        let (mut n, mut crossing) = (0, 0);
        for k in 0..250u32 {
            let a = k as f32 * 0.37;
            let r = [0.02, 3.0, 17.5, 40.0, 80.0][k as usize % 5];
            let z = [-1.7, 0.4, -0.2, 2.5][k as usize % 4];
            let x = if k % 31 == 30 {
                f32::NAN
            } else {
                r * libm::cosf(a)
            };
            for v in [x, r * libm::sinf(a), z, 0.5] {
                bytes.extend_from_slice(&v.to_ne_bytes());
            }
            n += 1;
            // Within 2 cm of the sensor, a point lies in the sensor's cell (0.1 m wide, centred
            // on it); every other finite point's ray crosses that cell.
            crossing += usize::from(x.is_finite() && r > 1.0);
        }
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        assert_eq!(points.len(), n);
        // The scan whole, or in views of `view` points (the last one shorter), the sort's
        // space left dirty (u32 or f32 words).
        let planes = |view: usize, per_pass: usize, float_space: bool| {
            let (mut obs, mut minh) = (vec![7.0f32; CELLS], vec![-3.0f32; CELLS]);
            let views = (0..n.div_ceil(view)).map(|v| points.range(v * view, (v + 1) * view));
            let written = if float_space {
                let mut space: Box<[f32; CELLS]> = vec![f32::NAN; CELLS].try_into().unwrap();
                exact_rays_in_passes(views, &mut obs, &mut minh, 0.25, per_pass, &mut space)
            } else {
                let mut space: Box<[u32; CELLS]> = vec![9; CELLS].try_into().unwrap();
                exact_rays_in_passes(views, &mut obs, &mut minh, 0.25, per_pass, &mut space)
            };
            // The sectors' counts and three words per ray of the longest block (here the
            // first: the first thirty points are finite).
            let finite = points.range(0, per_pass.max(1)).iter();
            let rays = finite.filter(|p| p.is_finite()).count();
            assert_eq!(written, order::SECTORS + 3 * rays, "{view} {per_pass}");
            (obs, minh)
        };
        let (obs, minh) = planes(n, POINTS_PER_PASS, false);
        let sensor = crate::geometry::SENSOR_CELL.linear();
        assert_eq!(obs[sensor], crossing as f32);
        assert!(obs.iter().all(|&o| o == libm::floorf(o) && o >= 0.0));
        assert_same_as_in_order(&points, &obs, &minh);
        for (view, per_pass, float_space) in [
            (n, 0, false),
            (n, 1, false),
            (n, 2, true),
            (n, 7, false),
            (n, 250, true),
            (9, 7, false),
            (9, 4, false),
            (1, 3, true),
            (7, POINTS_PER_PASS, true),
        ] {
            let (o, m) = planes(view, per_pass, float_space);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let what = format!("views of {view}, {per_pass} per pass");
            assert_eq!(bits(&o), bits(&obs), "observability, {what}");
            assert_eq!(bits(&m), bits(&minh), "min observed height, {what}");
        }
    }
}
