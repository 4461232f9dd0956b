//! Polar ray accumulation and the polar-to-cartesian lookup table (the paper's method, after
//! Homm et al. 2010).
//!
//! Every ray falls into one azimuth bin. Within its bin a ray passes every range bin that lies
//! wholly between the sensor and its point, so per scan it costs O(1): the bin where it ends is
//! counted, and one backward pass per azimuth turns "rays ending here" into "rays passing here"
//! (a suffix sum) and "steepest ray ending here" into "steepest ray passing here" (a suffix min).
//!
//! The lookup table, built once, lists for every cartesian cell the polar bins that overlap it,
//! each with a weight. The weights turn polar counts into an estimate of the exact transmission
//! count: rays of one bin spread over its arc width `r * dtheta`, and a ray of azimuth `theta`
//! crosses `(|cos theta| + |sin theta|) / c` cells per metre, so a bin contributes
//! `count * (|cos| + |sin|) / (c * dtheta) * integral over (cell ∩ bin) of dA / r` to a cell.
//! The integral is taken by supersampling each cell; samples are binned with the same function
//! as scan points. The estimate is rounded to a whole number of rays, as the exact layer counts
//! them. Heights are the minimum over the overlapping bins of each bin's lowest passing height
//! (NaN where the rounded count is 0).

use crate::geometry::{floor_f32, CellIndex, CELLS, CELL_SIZE_M, X_MIN_M, Y_MAX_M};
use crate::points::{PointChunk, StridedPoints, CHUNK};
use crate::Error;

/// Azimuth bins per sector of the bin plane (see [`PolarConfig::bins`]).
pub(crate) const SECTOR: usize = 16;
/// Most sectors: 65536 azimuth bins.
const MAX_SECTORS: usize = 65536 / SECTOR;

/// Bits of a packed table entry that hold the polar bin index.
const BIN_BITS: u32 = 22;
/// Bits of a packed table entry that hold the quantised weight.
const WEIGHT_BITS: u32 = 32 - BIN_BITS;
const BIN_MASK: u32 = (1 << BIN_BITS) - 1;
const WEIGHT_MASK: u32 = (1 << WEIGHT_BITS) - 1;
/// A quantised weight `q` stands for `q / WEIGHT_SCALE`; weights are clamped to `[0, 4)`.
const WEIGHT_SCALE: f64 = (1u32 << (WEIGHT_BITS - 2)) as f64;
/// Most distinct polar bins one cell may gather.
const MAX_BINS_PER_CELL: usize = 4096;
/// Most supersamples per cell edge.
const MAX_SAMPLES_PER_EDGE: usize = 64;

/// Resolution of the polar grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PolarConfig {
    /// Number of azimuth bins over a full turn, 16 to 65536.
    pub azimuth_bins: u32,
    /// Length of a range bin \[m\], 0.02 to 1.
    pub range_bin_m: f32,
}

impl Default for PolarConfig {
    fn default() -> Self {
        Self {
            azimuth_bins: 1024,
            range_bin_m: 0.1,
        }
    }
}

impl PolarConfig {
    /// Checks the ranges documented on the fields and that the bins fit the table's index.
    pub fn check(&self) -> Result<(), Error> {
        let ok_az = (16..=65536).contains(&self.azimuth_bins);
        let ok_r = self.range_bin_m >= 0.02 && self.range_bin_m <= 1.0;
        if ok_az && ok_r && self.full_bins() < (1usize << BIN_BITS) {
            Ok(())
        } else {
            Err(Error::InvalidConfig)
        }
    }

    /// Number of range bins: enough to reach the grid's farthest corner. On a configuration
    /// that fails [`PolarConfig::check`] the value is meaningless but never a panic (it
    /// saturates at `usize::MAX`).
    pub fn range_bins(&self) -> usize {
        let corner = libm::sqrt(X_MIN_M * X_MIN_M + Y_MAX_M * Y_MAX_M);
        // A float-to-int cast saturates (and gives 0 for NaN).
        (libm::ceil(corner / f64::from(self.range_bin_m)) as usize).saturating_add(1)
    }

    /// Number of polar bins as stored (407,168 for the default configuration).
    ///
    /// The plane goes by sectors of 16 consecutive azimuth bins (the last may have fewer; its
    /// rows still take 16 bins), one after the other; a sector keeps only the range bins that a
    /// point inside the grid can fall into at its azimuths, plus one overflow row for the rays
    /// that end beyond them, which pass every kept bin (a sector along the grid's long axis
    /// keeps more than one across it; about 30 % of `azimuth_bins * (range_bins + 1)` fall
    /// away). Within a sector the bins are range-major, so that the per-scan suffix pass runs
    /// across the sector's azimuths at once. On a configuration that fails
    /// [`PolarConfig::check`] the value is meaningless but never a panic (`16 * sectors *
    /// (range_bins + 1)`, saturating).
    pub fn bins(&self) -> usize {
        if self.check().is_err() {
            return self.full_bins();
        }
        (0..self.sectors())
            .map(|s| SECTOR * (self.reach(s) + 1))
            .sum()
    }

    /// `16 * sectors * (range_bins + 1)`, saturating: the bins of a plane that kept them all.
    fn full_bins(&self) -> usize {
        (self.sectors().saturating_mul(SECTOR)).saturating_mul(self.range_bins().saturating_add(1))
    }

    /// Number of sectors of the bin plane.
    pub(crate) fn sectors(&self) -> usize {
        (self.azimuth_bins as usize).div_ceil(SECTOR)
    }

    /// Azimuth bins of sector `s`.
    #[inline(always)]
    pub(crate) fn sector_width(&self, s: usize) -> usize {
        (self.azimuth_bins as usize)
            .saturating_sub(s * SECTOR)
            .min(SECTOR)
    }

    /// Range bins kept for sector `s`: above any range bin that a point inside the grid falls
    /// into at the sector's azimuths, at most [`PolarConfig::range_bins`].
    ///
    /// The farthest grid point within the sector's azimuths, widened by 1e-3 rad on each side
    /// (the azimuth polynomial is within 1e-5 rad), is found on the grid's border (at the two
    /// edge azimuths or at a corner between them), in f64. A point's f32 range exceeds its
    /// true range by less than one range bin, so `floor(farthest / range_bin_m) + 2` bins hold
    /// every such point.
    pub(crate) fn reach(&self, s: usize) -> usize {
        use core::f64::consts::{PI, TAU};
        let a = f64::from(self.azimuth_bins);
        let first = (s * SECTOR) as f64;
        let width = self.sector_width(s) as f64;
        let lo = TAU * first / a - PI - 1e-3;
        let hi = TAU * (first + width) / a - PI + 1e-3;
        // Half extents of the grid (it is symmetric about the sensor).
        let (xm, ym) = (-X_MIN_M, Y_MAX_M);
        let border = |t: f64| {
            let (c, s) = (libm::fabs(libm::cos(t)), libm::fabs(libm::sin(t)));
            (xm / c).min(ym / s)
        };
        let mut far = border(lo).max(border(hi));
        let corner = libm::atan2(ym, xm);
        for base in [corner, PI - corner, -corner, corner - PI] {
            if [base - TAU, base, base + TAU]
                .iter()
                .any(|&c| lo <= c && c <= hi)
            {
                far = far.max(libm::sqrt(xm * xm + ym * ym));
            }
        }
        let bins = libm::floor(far / f64::from(self.range_bin_m)) as usize + 2;
        bins.min(self.range_bins())
    }

    /// Azimuth bin of a direction `(x, y)` not at the origin.
    #[inline(always)]
    fn azimuth_bin(&self, x: f32, y: f32) -> usize {
        let turns = azimuth_turns(x, y);
        let b = (turns * self.azimuth_bins as f32) as usize;
        b.min(self.azimuth_bins as usize - 1)
    }
}

/// The square root of `x`, correctly rounded (IEEE 754) either way: with the `std` feature the
/// compiler's own instruction, encoded for the build's target; without it libm's. (libm's x86
/// `sqrtf` is inline assembly in the legacy SSE encoding, so in a build for AVX,
/// `-C target-cpu=native`, every call paid an SSE/AVX transition: polar mode took 27 ms
/// instead of 9.5 ms.)
#[inline(always)]
fn sqrtf(x: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        x.sqrt()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sqrtf(x)
    }
}

/// Azimuth of `(x, y)` in turns, `[0, 1]`, 0 at -x, counter-clockwise; a polynomial atan2
/// (max error ~1e-5 rad), much cheaper than libm's and used alike for scans and the table.
#[inline(always)]
fn azimuth_turns(x: f32, y: f32) -> f32 {
    let ax = if x < 0.0 { -x } else { x };
    let ay = if y < 0.0 { -y } else { y };
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    let a = if hi > 0.0 { lo / hi } else { 0.0 };
    let s = a * a;
    let mut r = ((-0.046_496_475 * s + 0.159_314_22) * s - 0.327_622_76) * s * a + a;
    if ay > ax {
        r = core::f32::consts::FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = core::f32::consts::PI - r;
    }
    if y < 0.0 {
        r = -r;
    }
    r * (0.5 / core::f32::consts::PI) + 0.5
}

/// The polar bin `(azimuth, range)` of a point with range `r` \[m\]; range `range_bins` stands for
/// every range past the last bin.
#[inline(always)]
fn polar_bin(cfg: &PolarConfig, range_bins: usize, x: f32, y: f32, r: f32) -> (usize, usize) {
    let a = cfg.azimuth_bin(x, y);
    let j = (r / cfg.range_bin_m) as usize;
    (a, j.min(range_bins))
}

/// The polar-to-cartesian lookup table, built once into caller-provided storage and shared
/// read-only by any number of [`PolarGrid`]s of the same configuration.
///
/// Storage: `u32` values. Cells go in groups of [`GROUP_CELLS`] (256) consecutive cells
/// (row-major order; the grid's last group has 253 cells and 3 unused ones, without entries).
/// Within a group the cells are ordered by their number of entries (fewest first, then by
/// position) and taken 8 at a time in that order into blocks of [`BLOCK_CELLS`] lanes, so
/// that a block's cells have about as many entries each. First come `BLOCKS + 1` block
/// offsets (32 blocks per group) and the number of real entries, then per group one byte per
/// cell, its place among the group's lanes (four to a `u32`), then the blocks' packed entries
/// (polar bin in the low 22 bits, quantised weight in the high 10). A block of depth `d` (the
/// largest entry count among its cells) holds `d` slots of [`BLOCK_CELLS`] entries: slot `k`
/// holds the `k`-th entry of each of its cells, lane by lane. A cell with fewer than `d`
/// entries repeats its last one with weight 0 (which changes neither its sum nor its minimum;
/// a cell without entries takes bin 0 with weight 0), so the remap reads every block without a
/// branch on the varying entry counts, and adds each cell's entries in the same order as a
/// plain per-cell list would. [`PolarLut::required_len`] gives the length (about 1.80 M
/// values, 7.2 MB, for the default configuration: 1.025 slots per entry; blocks of 8
/// consecutive cells padded to 1.32).
#[derive(Debug)]
pub struct PolarLut<E> {
    buf: E,
    config: PolarConfig,
}

impl<E: AsRef<[u32]>> PolarLut<E> {
    /// Length of the `u32` buffer the table needs for `config`: [`DEFAULT_LUT_LEN`] at once
    /// for the default configuration; for any other it runs the same sampling as
    /// [`PolarLut::build`], so it takes as long.
    pub fn required_len(config: PolarConfig) -> Result<usize, Error> {
        config.check()?;
        if config == PolarConfig::default() {
            return Ok(DEFAULT_LUT_LEN);
        }
        Ok(HEADER_LEN + count_slots(config))
    }

    /// Fails with [`Error::BufferTooShort`] when the storage (whose `AsRef` may change after
    /// `build`) no longer holds the offsets and every entry.
    pub(crate) fn check_storage(&self) -> Result<(), Error> {
        if self.buf.as_ref().len() < self.storage_len() {
            return Err(Error::BufferTooShort);
        }
        Ok(())
    }

    /// The configuration the table was built for.
    pub fn config(&self) -> PolarConfig {
        self.config
    }

    /// Number of `u32` values the table uses (header and slots): [`DEFAULT_LUT_LEN`] for the
    /// default configuration.
    pub fn storage_len(&self) -> usize {
        let slots = self.buf.as_ref().get(BLOCKS).map_or(0, |&n| n as usize);
        HEADER_LEN.saturating_add(slots)
    }

    /// Number of `(bin, weight)` entries (not counting the padding of the blocks).
    pub fn entries(&self) -> usize {
        self.buf.as_ref().get(BLOCKS + 1).map_or(0, |&n| n as usize)
    }

    /// Gives back the storage.
    pub fn into_inner(self) -> E {
        self.buf
    }

    /// The block offsets (`BLOCKS + 1`), the groups' cell orders and the slots.
    fn parts(&self) -> (&[u32], &[u32], &[u32]) {
        let b = self.buf.as_ref();
        let (head, slots) = b.split_at(HEADER_LEN.min(b.len()));
        let order = head.get(BLOCKS + 2..).unwrap_or(&[]);
        (head.get(..BLOCKS + 1).unwrap_or(&[]), order, slots)
    }
}

impl<E: AsRef<[u32]> + AsMut<[u32]>> PolarLut<E> {
    /// Builds the table for `config` into `buf`, which must hold at least
    /// [`PolarLut::required_len`] values (extra length is left unused).
    ///
    /// The sampling scratch (about 80 KiB) is on the calling thread's stack: the build needs
    /// about 100 KiB of it on x86-64 (`gridcore/tests/stack.rs` builds on a 128 KiB stack),
    /// where the mapper's calls need 24-32 KiB.
    pub fn build(buf: E, config: PolarConfig) -> Result<Self, Error> {
        Self::build_caching(buf, config, GROUP_CACHE)
    }

    /// [`PolarLut::build`], keeping at most `cache` entries of a group from sampling (at most
    /// [`GROUP_CACHE`]; a group with more is sampled twice).
    fn build_caching(mut buf: E, config: PolarConfig, cache: usize) -> Result<Self, Error> {
        config.check()?;
        let b = buf.as_mut();
        if b.len() < HEADER_LEN {
            return Err(Error::BufferTooShort);
        }
        let (head, slots) = b.split_at_mut(HEADER_LEN);
        let (offsets, order) = head.split_at_mut(BLOCKS + 2);
        let (offsets, order) = (offsets.as_chunks_mut::<BLOCKS_PER_GROUP>().0, order);
        let mut scratch = CellScratch::new(&config);
        let mut n = 0usize;
        let mut entries = 0usize;
        let groups = offsets
            .iter_mut()
            .zip(order.as_chunks_mut::<ORDER_WORDS>().0);
        for (group, (offsets, order)) in groups.enumerate() {
            let dst = slots.get_mut(n..).ok_or(Error::BufferTooShort)?;
            let (written, places) = scratch.write_group(&config, group, dst, offsets, n, cache)?;
            entries += scratch.group_entries;
            n += written;
            for (word, places) in order.iter_mut().zip(places.as_chunks::<4>().0) {
                *word = u32::from_le_bytes(*places);
            }
        }
        head[BLOCKS] = u32::try_from(n).map_err(|_| Error::InvalidConfig)?;
        head[BLOCKS + 1] = u32::try_from(entries).map_err(|_| Error::InvalidConfig)?;
        Ok(Self { buf, config })
    }
}

/// Cells per block of the lookup table (lanes of the remap).
pub const BLOCK_CELLS: usize = 8;
/// Consecutive cells whose blocks the lookup table forms in the order of their entry counts.
pub const GROUP_CELLS: usize = 256;
const BLOCKS_PER_GROUP: usize = GROUP_CELLS / BLOCK_CELLS;
/// Groups of the lookup table (the last one has cells past the grid, without entries).
const GROUPS: usize = CELLS.div_ceil(GROUP_CELLS);
/// Number of blocks of the lookup table.
const BLOCKS: usize = GROUPS * BLOCKS_PER_GROUP;
/// `u32` words of one group's cell order: a byte per cell (its place among the group's
/// lanes), four cells per word.
const ORDER_WORDS: usize = GROUP_CELLS / 4;
/// `u32` values before the table's slots: block offsets, the slot and entry counts, then every
/// group's cell order.
const HEADER_LEN: usize = BLOCKS + 2 + GROUPS * ORDER_WORDS;
/// Packed entries of one group that [`CellScratch::write_group`] keeps from sampling; a group
/// with more is sampled twice.
const GROUP_CACHE: usize = 8192;

/// Length of the lookup table of the default [`PolarConfig`] in `u32` values (header and
/// slots), known without sampling; a test samples it again.
pub const DEFAULT_LUT_LEN: usize = HEADER_LEN + DEFAULT_LUT_SLOTS;
const DEFAULT_LUT_SLOTS: usize = 1_614_936;

/// Number of table slots (entries with the blocks' padding) for `config` (a checked
/// configuration), by sampling every cell.
fn count_slots(config: PolarConfig) -> usize {
    let mut scratch = CellScratch::new(&config);
    let mut slots = 0;
    for group in 0..GROUPS {
        let mut counts = [0usize; GROUP_CELLS];
        for (lane, count) in counts.iter_mut().enumerate() {
            *count = scratch.sample(&config, group * GROUP_CELLS + lane);
        }
        let lanes = order_by_count(&counts);
        for block in lanes.as_chunks::<BLOCK_CELLS>().0 {
            slots += block_depth(&counts, block) * BLOCK_CELLS;
        }
    }
    slots
}

/// A group's cells (their offsets in the group) by their entry counts, fewest first, and by
/// offset among equal counts.
fn order_by_count(counts: &[usize; GROUP_CELLS]) -> [u8; GROUP_CELLS] {
    let mut lanes = [0u8; GROUP_CELLS];
    for (lane, l) in lanes.iter_mut().zip(0..=u8::MAX) {
        *lane = l;
    }
    lanes.sort_unstable_by_key(|&l| (counts[usize::from(l)], l));
    lanes
}

/// The most entries of the cells of one block (offsets in the group).
fn block_depth(counts: &[usize; GROUP_CELLS], block: &[u8; BLOCK_CELLS]) -> usize {
    block
        .iter()
        .map(|&l| counts[usize::from(l)])
        .max()
        .unwrap_or(0)
}

/// Per-cell sampling state of the table builder (on the stack, no allocation).
struct CellScratch {
    /// Where each sector of the bin plane starts, and the plane's length last.
    starts: [u32; MAX_SECTORS + 1],
    bins: [u32; MAX_BINS_PER_CELL],
    sums: [f32; MAX_BINS_PER_CELL],
    len: usize,
    samples: usize,
    /// One group's packed entries, cell after cell, while they fit.
    cache: [u32; GROUP_CACHE],
    /// Entries of the last group [`CellScratch::write_group`] wrote.
    group_entries: usize,
}

impl CellScratch {
    /// Scratch for the table of `cfg`, a checked configuration.
    fn new(cfg: &PolarConfig) -> Self {
        let mut starts = [0u32; MAX_SECTORS + 1];
        let mut start = 0;
        for (s, at) in starts.iter_mut().enumerate().take(cfg.sectors() + 1) {
            // Below 2^22 after `check`.
            *at = start as u32;
            start += SECTOR * (cfg.reach(s) + 1);
        }
        Self {
            starts,
            bins: [0; MAX_BINS_PER_CELL],
            sums: [0.0; MAX_BINS_PER_CELL],
            len: 0,
            samples: 1,
            cache: [0; GROUP_CACHE],
            group_entries: 0,
        }
    }

    /// Supersamples `cell`, collecting for each polar bin the sum of `r_bin / r_sample`; returns
    /// the number of distinct bins.
    fn sample(&mut self, cfg: &PolarConfig, cell: usize) -> usize {
        self.len = 0;
        let Some(c) = CellIndex::from_linear(cell) else {
            return 0;
        };
        let range_bins = cfg.range_bins();
        let dr = f64::from(cfg.range_bin_m);
        let x0 = X_MIN_M + c.col as f64 * CELL_SIZE_M;
        let y1 = Y_MAX_M - c.row as f64 * CELL_SIZE_M;
        let y0 = y1 - CELL_SIZE_M;
        let x1 = x0 + CELL_SIZE_M;
        // Nearest distance of the cell to the sensor decides the sampling density: about two
        // samples across the narrowest azimuth bin the cell meets.
        let nx = if x0 > 0.0 {
            x0
        } else if x1 < 0.0 {
            -x1
        } else {
            0.0
        };
        let ny = if y0 > 0.0 {
            y0
        } else if y1 < 0.0 {
            -y1
        } else {
            0.0
        };
        let near = libm::sqrt(nx * nx + ny * ny);
        let dtheta = core::f64::consts::TAU / f64::from(cfg.azimuth_bins);
        let want = 2.0 * CELL_SIZE_M / (near * dtheta).max(1e-9);
        let s = (libm::ceil(want.min(MAX_SAMPLES_PER_EDGE as f64)) as usize)
            .clamp(4, MAX_SAMPLES_PER_EDGE);
        self.samples = s * s;
        let step = CELL_SIZE_M / s as f64;
        for i in 0..s {
            let y = (y1 - (i as f64 + 0.5) * step) as f32;
            for k in 0..s {
                let x = (x0 + (k as f64 + 0.5) * step) as f32;
                let r = sqrtf(x * x + y * y);
                if r <= 0.0 {
                    continue;
                }
                let (a, j) = polar_bin(cfg, range_bins, x, y, r);
                // The sector's kept range bins (every grid point's, see `PolarConfig::reach`).
                let sector = a / SECTOR;
                let (Some(&start), Some(&end)) =
                    (self.starts.get(sector), self.starts.get(sector + 1))
                else {
                    continue;
                };
                let reach = ((end - start) as usize / SECTOR).saturating_sub(1);
                if j >= reach {
                    continue;
                }
                // The bin as the planes store it: by sectors, range-major within one.
                let bin = start + (j * SECTOR + a % SECTOR) as u32;
                let r_bin = ((j as f64 + 0.5) * dr) as f32;
                self.add(bin, r_bin / r);
            }
        }
        self.len
    }

    fn add(&mut self, bin: u32, w: f32) {
        // Samples arrive in scan order, so the bin is usually among the last few.
        for k in (0..self.len).rev() {
            if self.bins[k] == bin {
                self.sums[k] += w;
                return;
            }
        }
        if self.len < MAX_BINS_PER_CELL {
            self.bins[self.len] = bin;
            self.sums[self.len] = w;
            self.len += 1;
        }
    }

    /// The `e`-th entry of the last sampled cell, packed: its bin and its quantised weight.
    fn packed(&self, e: usize) -> u32 {
        let inv = 1.0 / self.samples as f64;
        let (bin, sum) = (self.bins[e], self.sums[e]);
        let w = (f64::from(sum) * inv * WEIGHT_SCALE + 0.5) as u32;
        (bin & BIN_MASK) | (w.min(WEIGHT_MASK) << BIN_BITS)
    }

    /// Samples the cells of `group` and writes its blocks into `dst` (which starts at the
    /// group's first slot, slot `first` of the table): the group's cells in the order of
    /// their entry counts (see [`order_by_count`]), 8 to a block, each block's cells lane by
    /// lane and padded to the block's depth, each block's first slot into `offsets`. Keeps
    /// at most `cache` entries from sampling; a group with more is sampled again cell by cell.
    /// Returns the slots written and every cell's place among the group's lanes.
    fn write_group(
        &mut self,
        cfg: &PolarConfig,
        group: usize,
        dst: &mut [u32],
        offsets: &mut [u32; BLOCKS_PER_GROUP],
        first: usize,
        cache: usize,
    ) -> Result<(usize, [u8; GROUP_CELLS]), Error> {
        let cache = cache.min(GROUP_CACHE);
        // Every cell's count, and its entries while they fit the cache.
        let mut counts = [0usize; GROUP_CELLS];
        let mut cached = 0usize;
        for (lane, count) in counts.iter_mut().enumerate() {
            // Past the grid's last cell `sample` finds no entry.
            *count = self.sample(cfg, group * GROUP_CELLS + lane);
            if cached + *count <= cache {
                for e in 0..*count {
                    self.cache[cached + e] = self.packed(e);
                }
            }
            cached += *count;
        }
        self.group_entries = cached;
        let resample = cached > cache;
        let mut starts = [0usize; GROUP_CELLS];
        let mut at = 0;
        for (start, &count) in starts.iter_mut().zip(counts.iter()) {
            *start = at;
            at += count;
        }
        let lanes = order_by_count(&counts);
        let mut n = 0;
        for (block, offset) in lanes.as_chunks::<BLOCK_CELLS>().0.iter().zip(offsets) {
            *offset = u32::try_from(first + n).map_err(|_| Error::InvalidConfig)?;
            let depth = block_depth(&counts, block);
            let slots = dst
                .get_mut(n..n + depth * BLOCK_CELLS)
                .ok_or(Error::BufferTooShort)?;
            for (lane, &cell) in block.iter().enumerate() {
                let cell = usize::from(cell);
                let count = counts[cell];
                if resample {
                    self.sample(cfg, group * GROUP_CELLS + cell);
                }
                let mut last = 0;
                for (e, slot) in slots.iter_mut().skip(lane).step_by(BLOCK_CELLS).enumerate() {
                    // The cell's entries, then its last bin with weight 0 (bin 0 for a cell
                    // without entries).
                    *slot = if e >= count {
                        last & BIN_MASK
                    } else if resample {
                        self.packed(e)
                    } else {
                        self.cache.get(starts[cell] + e).copied().unwrap_or(0)
                    };
                    last = *slot;
                }
            }
            n += depth * BLOCK_CELLS;
        }
        let mut places = [0u8; GROUP_CELLS];
        for (&cell, place) in lanes.iter().zip(0..=u8::MAX) {
            places[usize::from(cell)] = place;
        }
        Ok((n, places))
    }
}

/// Per-mapper polar accumulation state, in caller-provided `f32` storage of
/// [`PolarGrid::required_len`] values.
///
/// Layout: the bin plane in two halves (a value per polar bin in each, the bins by the sectors
/// of [`PolarConfig::bins`]), then the per-azimuth and per-range factor tables and the sector
/// table (two values per sector: where it starts in the plane and how many range bins it
/// keeps, as `u32` bits).
#[derive(Debug)]
pub struct PolarGrid<B> {
    buf: B,
    config: PolarConfig,
    range_bins: usize,
    /// Bins of the plane.
    bins: usize,
}

/// Views of a polar grid's storage.
///
/// The bin plane holds one of two things, by phase of the scan. While rays are added
/// ([`add_scan`]) each bin holds its *ray ends*: rays ending here (first half), steepest
/// slope z / r among them (second half). The suffix pass that ends it turns them, in place,
/// into *bin values*: the weight factor (passing rays x azimuth factor x range factor) and the
/// lowest passing height \[m\], which [`PolarGrid::remap`] reads (two gathers with one index
/// where the target has them); the next scan's [`add_scan`] first resets them to empty ray
/// ends. Where no ray ends or passes, the slope and the height are +inf (the height NaN in
/// the first range bin, +inf times 0): above every real one, so that plain comparisons take
/// the minima, which NaN-aware minima took with a NaN there (three instructions instead of one
/// per vector of bins). The same bits for every scan whose slopes are finite.
pub(crate) struct Parts<'a> {
    /// The two halves: ray ends before the suffix pass, bin values after (see above).
    pub(crate) bins: &'a mut [f32],
    /// The factors and the sector table, read-only during a scan.
    pub(crate) tables: Tables<'a>,
}

/// The read-only tables of a polar grid.
#[derive(Clone, Copy)]
pub(crate) struct Tables<'a> {
    pub(crate) config: PolarConfig,
    /// Per azimuth bin: `(|cos| + |sin|) / (c * dtheta)`, over the weights' quantisation scale.
    azimuth_factor: &'a [f32],
    /// Per range bin: `c^2 / r_bin`.
    range_factor: &'a [f32],
    /// Per sector: its first bin and its kept range bins, as `u32` bits.
    sectors: &'a [f32],
}

impl<B: AsRef<[f32]> + AsMut<[f32]>> PolarGrid<B> {
    /// Length of the `f32` buffer for `config`: `2 * bins` for the plane (see
    /// [`PolarConfig::bins`]) plus `azimuth_bins + range_bins` for the factor tables and two
    /// values per sector of 16 azimuth bins.
    pub fn required_len(config: PolarConfig) -> Result<usize, Error> {
        config.check()?;
        Ok(storage_len(&config, config.bins()))
    }

    /// Wraps `buf` (at least [`PolarGrid::required_len`] values) and fills its tables.
    pub fn new(mut buf: B, config: PolarConfig) -> Result<Self, Error> {
        let need = Self::required_len(config)?;
        if buf.as_mut().len() < need {
            return Err(Error::BufferTooShort);
        }
        let a = config.azimuth_bins as usize;
        let r = config.range_bins();
        let bins = config.bins();
        let mut grid = Self {
            buf,
            config,
            range_bins: r,
            bins,
        };
        let dtheta = core::f64::consts::TAU / a as f64;
        let dr = f64::from(config.range_bin_m);
        let b = grid.buf.as_mut();
        let (_, rest) = b.split_at_mut(2 * bins);
        let (azimuth_factor, rest) = rest.split_at_mut(a);
        let (range_factor, sectors) = rest.split_at_mut(r);
        for (k, g) in azimuth_factor.iter_mut().enumerate() {
            // Centre azimuth of bin k (0 at -x, counter-clockwise).
            let theta = (k as f64 + 0.5) * dtheta - core::f64::consts::PI;
            let spread = libm::fabs(libm::cos(theta)) + libm::fabs(libm::sin(theta));
            *g = (spread / (CELL_SIZE_M * dtheta) / WEIGHT_SCALE) as f32;
        }
        for (j, h) in range_factor.iter_mut().enumerate() {
            // c^2 / r_bin: the table weights carry the integral of r_bin / r over the overlap.
            *h = (CELL_SIZE_M * CELL_SIZE_M / ((j as f64 + 0.5) * dr)) as f32;
        }
        let mut start = 0;
        for (s, pair) in sectors.chunks_exact_mut(2).enumerate() {
            let reach = config.reach(s);
            pair[0] = f32::from_bits(start as u32);
            pair[1] = f32::from_bits(reach as u32);
            start += SECTOR * (reach + 1);
        }
        grid.clear();
        Ok(grid)
    }

    /// The configuration.
    pub fn config(&self) -> PolarConfig {
        self.config
    }

    /// Fails with [`Error::BufferTooShort`] when the storage (whose `AsRef` may change after
    /// `new`) is shorter than the configuration needs.
    pub(crate) fn check_storage(&self) -> Result<(), Error> {
        if self.buf.as_ref().len() < storage_len(&self.config, self.bins) {
            return Err(Error::BufferTooShort);
        }
        Ok(())
    }

    /// The plane and the tables (empty ones where the storage has shrunk).
    pub(crate) fn parts(&mut self) -> Parts<'_> {
        let config = self.config;
        let a = config.azimuth_bins as usize;
        let n = 2 * self.bins;
        let (r, sectors) = (self.range_bins, 2 * config.sectors());
        let b = self.buf.as_mut();
        let (bins, rest) = b.split_at_mut(n.min(b.len()));
        let (azimuth_factor, rest) = rest.split_at(a.min(rest.len()));
        let (range_factor, rest) = rest.split_at(r.min(rest.len()));
        let sectors = rest.get(..sectors).unwrap_or(&[]);
        Parts {
            bins,
            tables: Tables {
                config,
                azimuth_factor,
                range_factor,
                sectors,
            },
        }
    }

    /// Empties the plane.
    fn clear(&mut self) {
        clear_bins(self.parts().bins);
    }

    /// One scan's bin values from the finite points of `points` (see [`add_scan`]).
    pub(crate) fn add_scan(&mut self, points: &StridedPoints<'_>, height_offset: f32) {
        let Parts { bins, tables } = self.parts();
        add_scan(bins, &tables, points, height_offset);
    }

    /// Writes the remapped observability and min observed height planes. The plane keeps its
    /// bin values until the next scan's [`PolarGrid::add_scan`].
    pub(crate) fn remap<E: AsRef<[u32]>>(
        &mut self,
        lut: &PolarLut<E>,
        observability: &mut [f32],
        min_observed: &mut [f32],
    ) {
        remap_cells(lut, self.parts().bins, 0, observability, min_observed);
    }
}

/// `f32` values of a polar grid's storage with a plane of `bins` bins.
fn storage_len(cfg: &PolarConfig, bins: usize) -> usize {
    2 * bins + cfg.azimuth_bins as usize + cfg.range_bins() + 2 * cfg.sectors()
}

impl Tables<'_> {
    /// The first bin and the kept range bins of sector `s` (0 and 0 past the table).
    #[inline(always)]
    fn sector(&self, s: usize) -> (usize, usize) {
        match self.sectors.get(2 * s..2 * s + 2) {
            Some(&[start, reach]) => (start.to_bits() as usize, reach.to_bits() as usize),
            _ => (0, 0),
        }
    }
}

/// One scan into a bin plane with the sectors of `tables`: the plane emptied, the rays of the
/// finite points of `points` added as ray ends, then the suffix pass over every sector, which
/// turns "rays ending in bin" into the bin's weight factor (passing rays times the bin's factors)
/// and "steepest ray ending in bin" into the bin's lowest passing height \[m\], from the far range
/// inwards, across a sector's azimuths at once.
pub(crate) fn add_scan(
    bins: &mut [f32],
    tables: &Tables<'_>,
    points: &StridedPoints<'_>,
    height_offset: f32,
) {
    clear_bins(bins);
    add_rays_to(bins, tables, points);
    suffix_pass(bins, tables, height_offset);
}

/// The suffix pass (see [`add_scan`]) over every sector of the bin plane `bins`: its first half
/// holds the counts (then the weights), its second the slopes (then the heights).
fn suffix_pass(bins: &mut [f32], tables: &Tables<'_>, height_offset: f32) {
    let cfg = tables.config;
    let dr = cfg.range_bin_m;
    let (first, second) = halves(bins);
    for s in 0..cfg.sectors() {
        let (start, reach) = tables.sector(s);
        let width = cfg.sector_width(s);
        let rows = start..start + SECTOR * (reach + 1);
        let (Some(counts), Some(slopes)) = (first.get_mut(rows.clone()), second.get_mut(rows))
        else {
            return;
        };
        // The sector's azimuth factors, 0 past its width (a last sector narrower than 16 bins
        // keeps 16 in each row; no point and no table entry uses the others): whole rows of
        // 16 bins, so that the loop over a row vectorises.
        let mut azimuth_factor = [0.0f32; SECTOR];
        let factors = tables.azimuth_factor.get(s * SECTOR..s * SECTOR + width);
        for (a, &f) in azimuth_factor.iter_mut().zip(factors.unwrap_or(&[])) {
            *a = f;
        }
        let mut passing = [0.0f32; SECTOR];
        let mut steepest = [f32::INFINITY; SECTOR];
        let (count_rows, _) = counts.as_chunks_mut::<SECTOR>();
        let (slope_rows, _) = slopes.as_chunks_mut::<SECTOR>();
        let mut rows = count_rows.iter_mut().zip(slope_rows.iter_mut()).rev();
        // The overflow row seeds the accumulators: rays that pass every kept range bin.
        if let Some((over_counts, over_slopes)) = rows.next() {
            passing = *over_counts;
            steepest = *over_slopes;
        }
        for ((weights, heights), j) in rows.zip((0..reach).rev()) {
            let range_factor = tables.range_factor.get(j).copied().unwrap_or(0.0);
            let r_in = j as f32 * dr;
            let r_out = r_in + dr;
            // Ray ends in, bin values out (the same two slots), a row at a time through
            // locals, which the compiler keeps in vector registers.
            let (ending, ending_slope) = (*weights, *heights);
            let (mut w, mut h) = ([0.0f32; SECTOR], [0.0f32; SECTOR]);
            for k in 0..SECTOR {
                let r = if steepest[k] < 0.0 { r_out } else { r_in };
                w[k] = passing[k] * azimuth_factor[k] * range_factor;
                h[k] = height_offset + steepest[k] * r;
                passing[k] += ending[k];
                steepest[k] = if ending_slope[k] < steepest[k] {
                    ending_slope[k]
                } else {
                    steepest[k]
                };
            }
            (*weights, *heights) = (w, h);
        }
    }
}

/// The two halves of a bin plane: per bin a count (a weight after the suffix pass), then per
/// bin a slope (a height).
fn halves(plane: &mut [f32]) -> (&mut [f32], &mut [f32]) {
    let n = plane.len() / 2;
    let (first, second) = plane.split_at_mut(n);
    (first, second.get_mut(..n).unwrap_or(&mut []))
}

/// Empties a bin plane: no ray, no slope (+inf, see [`Parts`]).
fn clear_bins(plane: &mut [f32]) {
    let (counts, slopes) = halves(plane);
    counts.fill(0.0);
    slopes.fill(f32::INFINITY);
}

/// Adds the rays of the finite points of `points` to the ray ends of `bins`, a plane with the
/// sectors of `tables`.
///
/// By [`PointChunk`]s, in two passes: every point's bin and slope, then the additions.
fn add_rays_to(bins: &mut [f32], tables: &Tables<'_>, points: &StridedPoints<'_>) {
    let cfg = tables.config;
    let mut index = [0u32; CHUNK];
    let mut slope = [0.0f32; CHUNK];
    let azimuth_bins = cfg.azimuth_bins as f32;
    // Whole numbers below 2^22 after `check`, exact in f32.
    let last_azimuth = (cfg.azimuth_bins - 1) as f32;
    let last_range = cfg.range_bins() as f32;
    let (sectors, _) = tables.sectors.as_chunks::<2>();
    let Some(last_sector) = sectors.len().checked_sub(1) else {
        return;
    };
    let (counts, slopes) = halves(bins);
    PointChunk::new().for_each(points, |c, _| {
        for (k, (i, s)) in index.iter_mut().zip(slope.iter_mut()).enumerate() {
            let (x, y) = (c.x[k], c.y[k]);
            let r = sqrtf(x * x + y * y);
            // The bin of `polar_bin`: both clamped below 2^23 first, where `floor_f32` is the
            // cast (and min commutes with floor for the whole-number bounds).
            let a = floor_f32((azimuth_turns(x, y) * azimuth_bins).clamp(0.0, last_azimuth)) as i32;
            let j = floor_f32((r / cfg.range_bin_m).min(last_range)) as i32;
            // Its plane bin: a range past the sector's kept bins goes to its overflow row.
            let [start, reach] = sectors[((a / SECTOR as i32) as usize).min(last_sector)];
            let row = j.min(reach.to_bits() as i32);
            let bin = start.to_bits() + (row * SECTOR as i32 + a % SECTOR as i32) as u32;
            // No ray for a point that is not finite or has no xy extent: an index past any
            // plane.
            *i = if c.finite(k) & (r > 0.0) {
                bin
            } else {
                u32::MAX
            };
            *s = c.z[k] / r;
        }
        for (&i, &s) in index.iter().zip(slope.iter()).take(c.len) {
            let i = i as usize;
            if let (Some(count), Some(steepest)) = (counts.get_mut(i), slopes.get_mut(i)) {
                *count += 1.0;
                *steepest = if s < *steepest { s } else { *steepest };
            }
        }
    });
}

/// `(acc + 0.5) as i32 as f32` (the estimate rounded to whole rays) without the saturating
/// cast, which compiles to scalar code with branches: below 2^23 by [`floor_f32`], above it
/// `acc + 0.5` is whole already, and the cast's saturation at `i32::MAX` (2^31 as f32) and its
/// 0 for NaN are kept. For `acc >= 0` (a sum of products of non-negative weights and factors)
/// or NaN; a negative `acc` would give 0. Both roundings are computed and one is selected, so
/// that 8 of them unrolled still vectorise (with a branch, the compiler keeps them scalar).
#[inline(always)]
fn round_rays(acc: f32) -> f32 {
    let x = acc + 0.5;
    let x = if x >= 0.0 { x } else { 0.0 };
    // The largest f32 below 2^23 keeps `floor_f32` in its range.
    let small = floor_f32(x.min(8_388_607.5)) as i32 as f32;
    let large = x.min(2_147_483_648.0);
    if x < 8_388_608.0 {
        small
    } else {
        large
    }
}

/// Remaps the cells from group `first_group` on (cell `first_group * GROUP_CELLS`, for
/// `observability.len()` cells) from the bin values `values` (after [`add_scan`]) through
/// `lut` into the two planes' parts.
pub(crate) fn remap_cells<E: AsRef<[u32]>>(
    lut: &PolarLut<E>,
    values: &[f32],
    first_group: usize,
    observability: &mut [f32],
    min_observed: &mut [f32],
) {
    let (offsets, order, slots) = lut.parts();
    let (weights, heights) = values.split_at(values.len() / 2);
    let groups = observability
        .chunks_mut(GROUP_CELLS)
        .zip(min_observed.chunks_mut(GROUP_CELLS));
    for ((obs, minh), g) in groups.zip(first_group..) {
        let b = g * BLOCKS_PER_GROUP;
        let (Some(offsets), Some(order)) = (
            offsets.get(b..b + BLOCKS_PER_GROUP + 1),
            order.get(g * ORDER_WORDS..(g + 1) * ORDER_WORDS),
        ) else {
            return;
        };
        let mut places = [0u8; GROUP_CELLS];
        for (places, word) in places.as_chunks_mut::<4>().0.iter_mut().zip(order) {
            *places = word.to_le_bytes();
        }
        let group = Group {
            offsets,
            places: &places,
            slots,
        };
        group.remap(weights, heights, obs, minh);
    }
}

/// One group of the lookup table: its blocks' offsets (one more, the end), every cell's place
/// in the order of its blocks' lanes, and the table's slots.
struct Group<'a> {
    offsets: &'a [u32],
    places: &'a [u8; GROUP_CELLS],
    slots: &'a [u32],
}

impl Group<'_> {
    /// The group's cells into `obs` and `minh` (its first cells, all of them but in the grid's
    /// last group) from the bin plane's two halves after the suffix pass.
    ///
    /// Every block is gathered lane by lane over its slots, without a branch: the compiler may
    /// turn the lanes into vector gathers where it judges them faster (for Zen 2, AVX2, it does
    /// not and keeps scalar loads). The blocks' results go to the planes in the cells' order
    /// last, so that they are rounded 8 at a time.
    fn remap(&self, weights: &[f32], heights: &[f32], obs: &mut [f32], minh: &mut [f32]) {
        // Clamping a bin to the plane keeps the gathers free of bounds checks; only a table of
        // another configuration (refused before) could hold a bin past the plane.
        let Some(last) = weights.len().min(heights.len()).checked_sub(1) else {
            return;
        };
        // In u32 (the gathers take 32-bit indices): the bins fit 22 bits.
        let last = last.min(BIN_MASK as usize) as u32;
        let mut rays = [0.0f32; GROUP_CELLS];
        let mut height = [0.0f32; GROUP_CELLS];
        let results = rays
            .as_chunks_mut::<BLOCK_CELLS>()
            .0
            .iter_mut()
            .zip(height.as_chunks_mut::<BLOCK_CELLS>().0.iter_mut());
        for (ends, (rays, height)) in self.offsets.windows(2).zip(results) {
            let block = self
                .slots
                .get(ends[0] as usize..ends[1] as usize)
                .unwrap_or(&[]);
            let (block, _) = block.as_chunks::<BLOCK_CELLS>();
            let mut acc = [0.0f32; BLOCK_CELLS];
            let mut low = [f32::INFINITY; BLOCK_CELLS];
            for slot in block {
                for lane in 0..BLOCK_CELLS {
                    let p = slot[lane];
                    // The halves share the index (two gathers where the compiler uses them).
                    let i = (p & BIN_MASK).min(last) as usize;
                    let (weight, lowest_height) = (weights[i], heights[i]);
                    acc[lane] += (p >> BIN_BITS) as f32 * weight;
                    low[lane] = if lowest_height < low[lane] {
                        lowest_height
                    } else {
                        low[lane]
                    };
                }
            }
            // The exact layer counts whole rays: round the estimate to one. A cell estimated at
            // no ray has no observed height either.
            for lane in 0..BLOCK_CELLS {
                rays[lane] = round_rays(acc[lane]);
                height[lane] = if acc[lane] >= 0.5 {
                    low[lane]
                } else {
                    f32::NAN
                };
            }
        }
        let cells = obs.iter_mut().zip(minh.iter_mut());
        for ((obs, minh), &place) in cells.zip(self.places.iter()) {
            *obs = rays[usize::from(place)];
            *minh = height[usize::from(place)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec;

    #[test]
    fn rays_round_as_the_cast_does() {
        let mut cases = vec![
            0.0f32,
            0.49999997,
            0.5,
            1.5,
            2.5,
            8_388_607.5,
            8_388_608.0,
            3e9,
            1e30,
        ];
        cases.extend([f32::NAN, f32::INFINITY, -0.0, f32::MIN_POSITIVE]);
        let mut bits = 0u32;
        while bits < 0x7f80_0000 {
            cases.push(f32::from_bits(bits));
            bits += 4099;
        }
        for acc in cases {
            let want = (acc + 0.5) as i32 as f32;
            assert_eq!(
                round_rays(acc).to_bits(),
                want.to_bits(),
                "round_rays({acc:e})"
            );
        }
    }

    #[test]
    fn every_grid_point_falls_into_a_kept_range_bin() {
        // The farthest points of the grid lie on its border: walk it in 1 mm steps (corners
        // included) for configurations with sectors of every width, and check that each point's
        // range bin is one its sector keeps, as the table and the scans rely on.
        let (xm, ym) = (-X_MIN_M as f32, Y_MAX_M as f32);
        for (azimuth_bins, range_bin_m) in
            [(1024, 0.1), (16, 1.0), (17, 0.5), (1000, 0.02), (4099, 0.3)]
        {
            let cfg = PolarConfig {
                azimuth_bins,
                range_bin_m,
            };
            cfg.check().unwrap();
            let rb = cfg.range_bins();
            let check = |x: f32, y: f32| {
                let r = sqrtf(x * x + y * y);
                let (a, j) = polar_bin(&cfg, rb, x, y, r);
                let reach = cfg.reach(a / SECTOR);
                assert!(
                    j < reach,
                    "{cfg:?}: ({x}, {y}) in range bin {j}, sector keeps {reach}"
                );
            };
            let steps = 100_100;
            for k in 0..=steps {
                let x = -xm + 2.0 * xm * k as f32 / steps as f32;
                let y = -ym + 2.0 * ym * k as f32 / steps as f32;
                for (px, py) in [(x, ym), (x, -ym), (xm, y), (-xm, y)] {
                    check(px, py);
                }
            }
            let kept: usize = (0..cfg.sectors())
                .map(|s| SECTOR * (cfg.reach(s) + 1))
                .sum();
            assert_eq!(kept, cfg.bins());
            assert!(cfg.bins() <= cfg.full_bins());
        }
        // The default plane keeps 71 % of the full one.
        let cfg = PolarConfig::default();
        assert_eq!((cfg.bins(), cfg.full_bins()), (407_168, 575_488));
    }

    #[test]
    fn a_scans_bin_values_are_those_of_a_plain_per_bin_count() {
        // Every kept bin's weight and lowest passing height after `add_scan`, against counting
        // for each bin the rays of its azimuth that end in a farther range bin. 1000 azimuth
        // bins leave a last sector of 8: its other lanes must not disturb the real ones.
        use std::vec::Vec;
        for (azimuth_bins, range_bin_m, offset) in [(1024, 0.1, 0.0), (1000, 0.3, 1.73)] {
            let cfg = PolarConfig {
                azimuth_bins,
                range_bin_m,
            };
            let mut grid = PolarGrid::new(
                vec![0.0f32; PolarGrid::<&mut [f32]>::required_len(cfg).unwrap()],
                cfg,
            )
            .unwrap();
            // Rings of points at every azimuth, near and far (past the grid too), and a few
            // that are not rays (at the sensor, not finite).
            let mut records: Vec<[f32; 4]> = Vec::new();
            for k in 0..3000 {
                let theta = k as f32 * 0.0021;
                let r = [2.3f32, 7.9, 19.4, 41.0, 75.0][k % 5] + (k % 7) as f32 * 0.11;
                let z = [-1.7f32, -0.4, 0.0, 0.9, 3.2][k % 3 + (k % 4) / 2];
                records.push([r * theta.cos(), r * theta.sin(), z, 0.5]);
            }
            records.push([0.0, 0.0, 1.0, 0.5]);
            records.push([f32::NAN, 1.0, 1.0, 0.5]);
            let bytes: Vec<u8> = records
                .iter()
                .flatten()
                .flat_map(|v| v.to_ne_bytes())
                .collect();
            let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
            grid.add_scan(&points, offset);
            let range_bins = cfg.range_bins();
            // Per azimuth bin: each ray's range bin and slope.
            let mut rays: Vec<Vec<(usize, f32)>> = vec![Vec::new(); azimuth_bins as usize];
            for p in &records {
                let r = sqrtf(p[0] * p[0] + p[1] * p[1]);
                if p.iter().all(|v| v.is_finite()) && r > 0.0 {
                    let (a, j) = polar_bin(&cfg, range_bins, p[0], p[1], r);
                    rays[a].push((j, p[2] / r));
                }
            }
            let Parts { bins, tables } = grid.parts();
            let half = bins.len() / 2;
            let mut start = 0;
            let mut checked = 0;
            for s in 0..cfg.sectors() {
                let reach = cfg.reach(s);
                for lane in 0..cfg.sector_width(s) {
                    let a = s * SECTOR + lane;
                    for j in 0..reach {
                        let passing: Vec<f32> = rays[a]
                            .iter()
                            .filter(|&&(end, _)| end > j)
                            .map(|&(_, slope)| slope)
                            .collect();
                        let steepest = passing.iter().copied().fold(f32::INFINITY, f32::min);
                        let weight = passing.len() as f32
                            * tables.azimuth_factor[a]
                            * tables.range_factor[j];
                        let r_in = j as f32 * range_bin_m;
                        let r = if steepest < 0.0 {
                            r_in + range_bin_m
                        } else {
                            r_in
                        };
                        let i = start + j * SECTOR + lane;
                        assert_eq!(
                            bins[i].to_bits(),
                            weight.to_bits(),
                            "weight, bin ({a}, {j})"
                        );
                        if passing.is_empty() {
                            assert!(!bins[half + i].is_finite(), "height, bin ({a}, {j})");
                        } else {
                            let h = offset + steepest * r;
                            assert_eq!(bins[half + i].to_bits(), h.to_bits(), "height ({a}, {j})");
                            checked += 1;
                        }
                    }
                }
                start += SECTOR * (reach + 1);
            }
            assert!(checked > 1000, "{checked} bins with rays");
        }
    }

    #[test]
    fn the_blocked_remap_equals_a_plain_per_cell_remap() {
        // A coarse configuration keeps the table small; the bin values are made up, with heights
        // below every real one where a wrong padding would pick them up. As after a scan's
        // suffix pass, a bin without a passing ray (weight 0) has no height (+inf, or NaN at
        // range 0), and every other bin a finite one.
        let cfg = PolarConfig {
            azimuth_bins: 64,
            range_bin_m: 1.0,
        };
        let lut = PolarLut::build(
            vec![0u32; PolarLut::<&[u32]>::required_len(cfg).unwrap()],
            cfg,
        )
        .unwrap();
        let bins = cfg.bins();
        // The plane's two halves: every bin's weight, then every bin's height.
        let mut values = vec![0.0f32; 2 * bins];
        for k in 0..bins {
            let h = (k * 7919 % 1000) as f32 / 100.0 - 5.0;
            values[k] = (k % 13) as f32 * 0.37;
            values[bins + k] = match (k % 13, k % 5) {
                (0, 0) => f32::NAN,
                (0, _) => f32::INFINITY,
                (_, 1) => -1000.0 - k as f32,
                _ => h,
            };
        }
        // Bin 0 (the padding of cells without entries) lowest of all.
        values[bins] = -1e6;
        let mut obs = vec![0.0f32; CELLS];
        let mut minh = vec![0.0f32; CELLS];
        remap_cells(&lut, &values, 0, &mut obs, &mut minh);
        // The reference: every cell's entries as sampled, in order, one cell at a time.
        let mut scratch = CellScratch::new(&cfg);
        let mut padded = 0;
        for cell in 0..CELLS {
            let n = scratch.sample(&cfg, cell);
            let inv = 1.0 / scratch.samples as f64;
            let (mut acc, mut low) = (0.0f32, f32::NAN);
            for (&bin, &sum) in scratch.bins.iter().zip(scratch.sums.iter()).take(n) {
                let w = ((f64::from(sum) * inv * WEIGHT_SCALE + 0.5) as u32).min(WEIGHT_MASK);
                let i = bin as usize;
                acc += w as f32 * values[i];
                low = low.min(values[bins + i]);
            }
            let rays = (acc + 0.5) as i32 as f32;
            let h = if acc >= 0.5 { low } else { f32::NAN };
            assert_eq!(
                obs[cell].to_bits(),
                rays.to_bits(),
                "observability of cell {cell}"
            );
            assert_eq!(
                minh[cell].to_bits(),
                h.to_bits(),
                "min observed height of cell {cell}"
            );
            padded += n;
        }
        assert_eq!(lut.entries(), padded);
        // Blocks do pad: more slots than entries.
        assert!(lut.storage_len() - HEADER_LEN > padded);
    }

    #[test]
    fn the_table_pads_little_and_a_group_sampled_again_gives_the_same_slots() {
        // Groups whose entries do not fit the builder's cache are sampled again cell by cell;
        // no cache at all takes that path for every group, which the default configuration
        // takes for none of its groups.
        let cfg = PolarConfig {
            azimuth_bins: 1024,
            range_bin_m: 0.5,
        };
        let len = PolarLut::<&[u32]>::required_len(cfg).unwrap();
        let cached = PolarLut::build(vec![0u32; len], cfg).unwrap();
        let sampled = PolarLut::build_caching(vec![0u32; len], cfg, 0).unwrap();
        assert!(cached.entries() > 0);
        assert_eq!(cached.entries(), sampled.entries());
        // Blocks of cells with equal entry counts pad little (this configuration: 1.04 slots
        // per entry; blocks of 8 consecutive cells padded 1.32 in the default one).
        let slots = cached.storage_len() - HEADER_LEN;
        assert!(slots * 100 < cached.entries() * 105, "{slots} slots");
        assert!(cached.into_inner() == sampled.into_inner());
    }

    #[test]
    fn std_and_libm_square_roots_give_the_same_bits() {
        // The `std` feature swaps libm's sqrtf for std's: both must be correctly rounded. Every
        // 97th f32 bit pattern of the non-negative finite range, and the edges.
        let mut bits = 0u32;
        while bits < 0x7f80_0000 {
            let x = f32::from_bits(bits);
            assert_eq!(x.sqrt().to_bits(), libm::sqrtf(x).to_bits(), "sqrt({x:e})");
            bits += 97;
        }
        for x in [0.0f32, -0.0, f32::MIN_POSITIVE, f32::MAX, 1.0, 2.0, 1e-45] {
            assert_eq!(x.sqrt().to_bits(), libm::sqrtf(x).to_bits(), "sqrt({x:e})");
        }
    }
}
