//! The remap: each cartesian cell's dense values from the bin values through the lookup table.

use super::*;

/// `(acc + 0.5) as i32 as f32` (the estimate rounded to whole rays) without the saturating
/// cast, which compiles to scalar code with branches: below 2^23 by [`floor_f32`], above it
/// `acc + 0.5` is whole already, and the cast's saturation at `i32::MAX` (2^31 as f32) and its
/// 0 for NaN are kept. For `acc >= 0` (a sum of products of non-negative weights and factors)
/// or NaN; a negative `acc` would give 0. Both roundings are computed and one is selected, so
/// that 8 of them unrolled still vectorise (with a branch, the compiler keeps them scalar).
#[inline(always)]
pub(super) fn round_rays(acc: f32) -> f32 {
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
    remap_groups(
        lut,
        values,
        first_group,
        observability,
        min_observed,
        |_, _| {},
        add_slot,
    );
}

/// [`remap_cells`] compiled for AVX2 ([`crate::isa`]), which also asks the CPU to fetch the
/// table [`PREFETCH_AHEAD`] words ahead of the block it reads: the table (7.2 MB for the
/// default configuration) is read once per scan, start to end, and the hardware's own
/// prefetching of that stream left the remap waiting for it (on a Zen 5 VM polar mode ran
/// about a tenth faster with the hint; `docs/performance-log.md`, "The remap's prefetch").
/// The hint changes no value.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
#[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
pub(crate) fn remap_cells_avx2<E: AsRef<[u32]>>(
    lut: &PolarLut<E>,
    values: &[f32],
    first_group: usize,
    observability: &mut [f32],
    min_observed: &mut [f32],
) {
    use core::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
    // A prefetch is a hint that never faults, whatever the address: the pointer is never
    // read through. (Callable without `unsafe` here: its feature, SSE, is among this
    // function's.)
    let prefetch = |slots: &[u32], at: usize| {
        let line = slots.as_ptr().wrapping_add(at.min(slots.len()));
        _mm_prefetch::<_MM_HINT_T0>(line.cast());
    };
    remap_groups(
        lut,
        values,
        first_group,
        observability,
        min_observed,
        prefetch,
        |sums, slot, pairs, last| add_slot_avx2(sums, slot, pairs, last),
    );
}

/// How far ahead of the block it reads the AVX2 remap asks for the table, in words (8 KiB).
/// 1024 and 2048 did alike, 512 did not help (`docs/performance-log.md`, "The remap's
/// prefetch"). The baseline copy's hint does nothing.
const PREFETCH_AHEAD: usize = 2048;

/// The remap of [`remap_cells`], with `prefetch(slots, at)` called for the table lines from
/// word `at` on, ahead of each block, and `add_slot` ([`add_slot`] or its AVX copy) for each
/// slot of a block.
#[inline(always)]
fn remap_groups<E: AsRef<[u32]>>(
    lut: &PolarLut<E>,
    values: &[f32],
    first_group: usize,
    observability: &mut [f32],
    min_observed: &mut [f32],
    prefetch: impl Fn(&[u32], usize) + Copy,
    add_slot: impl Fn(&mut Sums, &[u32; BLOCK_CELLS], &[[f32; 2]], u32) + Copy,
) {
    let (offsets, order, slots) = lut.parts();
    let (pairs, _) = values.as_chunks::<2>();
    let groups = observability
        .chunks_mut(GROUP_CELLS)
        .zip(min_observed.chunks_mut(GROUP_CELLS));
    for ((obs, minh), g) in groups.zip(first_group..) {
        let b = g * BLOCKS_PER_GROUP;
        let (Some(offsets), Some(order)) = (
            offsets.get(b..b + BLOCKS_PER_GROUP + 1),
            order
                .get(g * ORDER_WORDS..(g + 1) * ORDER_WORDS)
                .and_then(|o| <&[u32; ORDER_WORDS]>::try_from(o).ok()),
        ) else {
            return;
        };
        // A whole-array map, which compiles to a plain copy (a loop over the words into a byte
        // array did not always).
        let places = order.map(u32::to_le_bytes);
        let Ok(places) = <&[u8; GROUP_CELLS]>::try_from(places.as_flattened()) else {
            return;
        };
        let group = Group {
            offsets,
            places,
            slots,
        };
        group.remap(pairs, obs, minh, prefetch, add_slot);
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
    /// last group) from the bin plane's pairs after the suffix pass.
    ///
    /// Every block is summed over its slots, 8 lanes at a time, without a branch. The blocks'
    /// results go to the planes in the cells' order last, so that they are rounded 8 at a
    /// time.
    #[inline(always)]
    fn remap(
        &self,
        pairs: &[[f32; 2]],
        obs: &mut [f32],
        minh: &mut [f32],
        prefetch: impl Fn(&[u32], usize),
        add_slot: impl Fn(&mut Sums, &[u32; BLOCK_CELLS], &[[f32; 2]], u32),
    ) {
        // The last bin, to clamp the bins to (see `add_slot`).
        let Some(last) = pairs.len().checked_sub(1) else {
            return;
        };
        // In u32, as the table's bins (they fit 22 bits).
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
            // Three lines (a block's 6.3 slots of 8 words on average), some way ahead.
            for line in 0..3 {
                prefetch(self.slots, ends[0] as usize + PREFETCH_AHEAD + 16 * line);
            }
            let (block, _) = block.as_chunks::<BLOCK_CELLS>();
            let mut sums = Sums {
                acc: [0.0; BLOCK_CELLS],
                low: [f32::INFINITY; BLOCK_CELLS],
            };
            for slot in block {
                add_slot(&mut sums, slot, pairs, last);
            }
            let Sums { acc, low } = sums;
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

/// A block's running sums over its slots, one lane per cell: the estimated rays (weights
/// times the entries' factors) and the lowest passing height.
struct Sums {
    acc: [f32; BLOCK_CELLS],
    low: [f32; BLOCK_CELLS],
}

/// Adds one slot of a block (its 8 entries, a cell's each) to `sums`, lane by lane, from the
/// bin values `pairs` (every bin clamped to `last`: only a table of another configuration,
/// refused before, could hold a bin past the plane, and the clamp keeps the loads free of
/// bounds checks).
#[inline(always)]
fn add_slot(sums: &mut Sums, slot: &[u32; BLOCK_CELLS], pairs: &[[f32; 2]], last: u32) {
    let lanes = sums.acc.iter_mut().zip(sums.low.iter_mut());
    for (&p, (acc, low)) in slot.iter().zip(lanes) {
        let [weight, lowest_height] = pairs[(p & BIN_MASK).min(last) as usize];
        *acc += (p >> BIN_BITS) as f32 * weight;
        *low = if lowest_height < *low {
            lowest_height
        } else {
            *low
        };
    }
}

/// [`add_slot`] in AVX vectors, for the AVX2 copy: each bin's two values in one 64-bit load,
/// two bins to a 128-bit half, and the 8 weights and 8 heights split out of the 16 values by
/// two shuffles. Written lane by lane, the compiler loads the 16 values one by one (and
/// inserts each into its vector), or, for a CPU with AVX-512, gathers them: both slower
/// (`docs/performance-log.md`, "The bin values in pairs"). The same operations on the same
/// values as `add_slot`, lane for lane (a product, then a sum: no fused multiply-add; the
/// minimum that keeps the running one unless the new height is lower), so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
#[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
#[inline]
fn add_slot_avx2(sums: &mut Sums, slot: &[u32; BLOCK_CELLS], pairs: &[[f32; 2]], last: u32) {
    use core::arch::x86_64::{
        __m256, __m256i, _mm256_add_ps, _mm256_castpd_ps, _mm256_cvtepi32_ps, _mm256_min_ps,
        _mm256_mul_ps, _mm256_setr_pd, _mm256_shuffle_ps,
    };
    // Lane k's bin values as one f64's bits, weight in the low half (the clamp right at the
    // load, where the compiler sees it bound the index).
    let pair =
        |k: usize| bytemuck::cast::<[f32; 2], f64>(pairs[(slot[k] & BIN_MASK).min(last) as usize]);
    // 128-bit halves (0, 1 | 4, 5) and (2, 3 | 6, 7): a shuffle within the halves then puts
    // the weights, and the heights, of lanes 0-7 in order.
    let a = _mm256_castpd_ps(_mm256_setr_pd(pair(0), pair(1), pair(4), pair(5)));
    let b = _mm256_castpd_ps(_mm256_setr_pd(pair(2), pair(3), pair(6), pair(7)));
    let weights = _mm256_shuffle_ps::<0b10_00_10_00>(a, b);
    let heights = _mm256_shuffle_ps::<0b11_01_11_01>(a, b);
    // The factors: below 2^10, the same as a signed conversion.
    let factors = _mm256_cvtepi32_ps(bytemuck::cast::<[u32; BLOCK_CELLS], __m256i>(
        slot.map(|p| p >> BIN_BITS),
    ));
    let acc: __m256 = bytemuck::cast(sums.acc);
    let low: __m256 = bytemuck::cast(sums.low);
    sums.acc = bytemuck::cast(_mm256_add_ps(acc, _mm256_mul_ps(factors, weights)));
    // `minps(x, y)` is `x < y ? x : y`: the new height where it is lower, else the running one.
    sums.low = bytemuck::cast(_mm256_min_ps(heights, low));
}
