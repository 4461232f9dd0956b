//! The lookup table: for every cartesian cell the polar bins that overlap it and their weights,
//! built once by supersampling the cells, in blocks of cells with about as many entries.

use super::*;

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

    /// The remap's work for the cells of the groups before `group` (at most the grid's
    /// groups), in the units that the parallel remap balances its bands by: the table words
    /// of those groups' blocks, plus one per cell (a cell's rounding and its two stores cost
    /// about what one word's gather and addition do; fitted to the remap's bands timed on a
    /// Zen 5 VM, `docs/performance-log.md`, "The remap's bands by work"). Never decreases
    /// with `group`.
    pub(crate) fn work_before(&self, group: usize) -> u64 {
        let (offsets, _, _) = self.parts();
        let g = group.min(GROUPS);
        let words = offsets
            .get(g * BLOCKS_PER_GROUP)
            .map_or(0, |&o| u64::from(o));
        words + (g * GROUP_CELLS) as u64
    }

    /// The cells of each of `out.len()` bands of the remap of the `cells` cells from group
    /// `first` on, into `out` (the parallel remap's bands). The bands are whole groups (the
    /// one that reaches the grid's last, partial group takes it; any after it are empty) of
    /// shrinking work by [`PolarLut::work_before`]: of `n` bands, band `k` (from 0) has a share
    /// `(n - k) / (1 + 2 + ... + n)` of the work, and each ends at the first group border where
    /// the work from `first` reaches its bands' shares. An executor that starts them in order as
    /// its threads get free starts the smallest last, so that a thread that ends first waits at
    /// most about one small band for the others. (Bands of equal cells were up to 1.7x apart in
    /// work: the cells about the sensor's row overlap more polar bins.)
    pub(crate) fn remap_bands(&self, first: usize, cells: usize, out: &mut [usize]) {
        let n = out.len() as u64;
        let end = first + cells.div_ceil(GROUP_CELLS);
        let start_work = self.work_before(first);
        let total = self.work_before(end).saturating_sub(start_work);
        let (mut at, mut left) = (first, cells);
        let last = out.len().saturating_sub(1);
        for (k, size) in out.iter_mut().enumerate() {
            if k == last {
                *size = left;
                break;
            }
            // The shares of bands 0..=k: (n + (n - 1) + ... + (n - k)) / (n (n + 1) / 2).
            let k = k as u64;
            let share = start_work + total * (k + 1) * (2 * n - k) / (n * (n + 1));
            let mut stop = at;
            while stop < end && self.work_before(stop) < share {
                stop += 1;
            }
            *size = ((stop - at) * GROUP_CELLS).min(left);
            left -= *size;
            at = stop;
        }
    }

    /// Gives back the storage.
    pub fn into_inner(self) -> E {
        self.buf
    }

    /// The block offsets (`BLOCKS + 1`), the groups' cell orders and the slots.
    pub(super) fn parts(&self) -> (&[u32], &[u32], &[u32]) {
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
    pub(super) fn build_caching(
        mut buf: E,
        config: PolarConfig,
        cache: usize,
    ) -> Result<Self, Error> {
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
pub(super) const BLOCKS_PER_GROUP: usize = GROUP_CELLS / BLOCK_CELLS;
/// Groups of the lookup table (the last one has cells past the grid, without entries).
pub(super) const GROUPS: usize = CELLS.div_ceil(GROUP_CELLS);
/// Number of blocks of the lookup table.
pub(super) const BLOCKS: usize = GROUPS * BLOCKS_PER_GROUP;
/// `u32` words of one group's cell order: a byte per cell (its place among the group's
/// lanes), four cells per word.
pub(super) const ORDER_WORDS: usize = GROUP_CELLS / 4;
/// `u32` values before the table's slots: block offsets, the slot and entry counts, then every
/// group's cell order.
pub(super) const HEADER_LEN: usize = BLOCKS + 2 + GROUPS * ORDER_WORDS;
/// Packed entries of one group that [`CellScratch::write_group`] keeps from sampling; a group
/// with more is sampled twice.
pub(super) const GROUP_CACHE: usize = 8192;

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
pub(super) struct CellScratch {
    /// Where each sector of the bin plane starts, and the plane's length last.
    starts: [u32; MAX_SECTORS + 1],
    pub(super) bins: [u32; MAX_BINS_PER_CELL],
    pub(super) sums: [f32; MAX_BINS_PER_CELL],
    len: usize,
    pub(super) samples: usize,
    /// One group's packed entries, cell after cell, while they fit.
    cache: [u32; GROUP_CACHE],
    /// Entries of the last group [`CellScratch::write_group`] wrote.
    group_entries: usize,
}

impl CellScratch {
    /// Scratch for the table of `cfg`, a checked configuration.
    pub(super) fn new(cfg: &PolarConfig) -> Self {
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
    pub(super) fn sample(&mut self, cfg: &PolarConfig, cell: usize) -> usize {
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
