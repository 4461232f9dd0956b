//! A mapper's polar state: the bin plane that one scan's rays go into, the suffix pass that
//! turns ray ends into passing rays, and the factor tables.

use super::*;

/// Per-mapper polar accumulation state, in caller-provided `f32` storage of
/// [`PolarGrid::required_len`] values.
///
/// Layout: the bin plane (two values per polar bin, side by side, the bins by the sectors of
/// [`PolarConfig::bins`]), then the per-azimuth and per-range factor tables and the sector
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
/// The bin plane holds one of two things, by phase of the scan, as a pair of values per bin
/// (bin `b` at `2b` and `2b + 1`). While rays are added ([`add_scan`]) each bin holds its
/// *ray ends*: rays ending here (first), steepest slope z / r among them (second). The suffix
/// pass that ends it turns them, in place, into *bin values*: the weight factor (passing rays
/// x azimuth factor x range factor) and the lowest passing height \[m\], which
/// [`PolarGrid::remap`] reads (both in one 64-bit load in the AVX2 copy); the next scan's
/// [`add_scan`] first resets them to empty ray ends. Where no ray ends or passes, the slope
/// and the height are +inf (the height NaN in the first range bin, +inf times 0): above every
/// real one, so that plain comparisons take the minima, which NaN-aware minima took with a NaN
/// there (three instructions instead of one per vector of bins). The same bits for every scan
/// whose slopes are finite.
pub(crate) struct Parts<'a> {
    /// The pairs: ray ends before the suffix pass, bin values after (see above).
    pub(crate) bins: &'a mut [f32],
    /// The factors and the sector table, read-only during a scan.
    pub(crate) tables: Tables<'a>,
}

/// The read-only tables of a polar grid.
#[derive(Clone, Copy)]
pub(crate) struct Tables<'a> {
    pub(crate) config: PolarConfig,
    /// Per azimuth bin: `(|cos| + |sin|) / (c * dtheta)`, over the weights' quantisation scale.
    pub(super) azimuth_factor: &'a [f32],
    /// Per range bin: `c^2 / r_bin`.
    pub(super) range_factor: &'a [f32],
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

    /// [`PolarGrid::add_scan`] compiled for AVX2 ([`crate::isa`]).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    pub(crate) fn add_scan_avx2(&mut self, points: &StridedPoints<'_>, height_offset: f32) {
        let Parts { bins, tables } = self.parts();
        add_scan_avx2(bins, &tables, points, height_offset);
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

    /// [`PolarGrid::remap`] compiled for AVX2 ([`crate::isa`]).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    pub(crate) fn remap_avx2<E: AsRef<[u32]>>(
        &mut self,
        lut: &PolarLut<E>,
        observability: &mut [f32],
        min_observed: &mut [f32],
    ) {
        remap_cells_avx2(lut, self.parts().bins, 0, observability, min_observed);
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

/// [`add_scan`] compiled for AVX2 ([`crate::isa`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
#[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
pub(crate) fn add_scan_avx2(
    bins: &mut [f32],
    tables: &Tables<'_>,
    points: &StridedPoints<'_>,
    height_offset: f32,
) {
    clear_bins(bins);
    add_rays_to_avx2(bins, tables, points);
    suffix_pass(bins, tables, height_offset);
}

/// The suffix pass (see [`add_scan`]) over every sector of the bin plane `bins`: per bin a
/// count and a slope (then a weight and a height).
#[inline(always)]
fn suffix_pass(bins: &mut [f32], tables: &Tables<'_>, height_offset: f32) {
    let cfg = tables.config;
    let dr = cfg.range_bin_m;
    let pairs = pairs(bins);
    for s in 0..cfg.sectors() {
        let (start, reach) = tables.sector(s);
        let width = cfg.sector_width(s);
        let Some(sector) = pairs.get_mut(start..start + SECTOR * (reach + 1)) else {
            return;
        };
        // The sector's azimuth factors, 0 past its width (a last sector narrower than 16 bins
        // keeps 16 in each row; no point and no table entry uses the others), at the even
        // places of a row's 32 values (its bins' counts, then weights): whole rows, so that
        // the loop over a row vectorises.
        let mut azimuth_factor = [0.0f32; 2 * SECTOR];
        let factors = tables.azimuth_factor.get(s * SECTOR..s * SECTOR + width);
        for (a, &f) in azimuth_factor
            .iter_mut()
            .step_by(2)
            .zip(factors.unwrap_or(&[]))
        {
            *a = f;
        }
        // Rows of 16 bins, each a count and a slope (then a weight and a height).
        let (rows, _) = sector.as_flattened_mut().as_chunks_mut::<{ 2 * SECTOR }>();
        let mut rows = rows.iter_mut().rev();
        // The accumulators, placed as a row's values: per bin the rays passing (even places)
        // and the steepest slope among them (odd). The overflow row, which every sector has,
        // seeds them: rays that pass every kept range bin.
        let Some(over) = rows.next() else {
            continue;
        };
        let mut passing = *over;
        for (row, j) in rows.zip((0..reach).rev()) {
            let range_factor = tables.range_factor.get(j).copied().unwrap_or(0.0);
            let r_in = j as f32 * dr;
            let r_out = r_in + dr;
            // Ray ends in, bin values out (the same two places), a row at a time through
            // locals, which the compiler keeps in vector registers. Every place computes both
            // values and keeps its own, so that the loop needs no shuffle between the bins'
            // counts and slopes.
            let mut values = [0.0f32; 2 * SECTOR];
            for (k, acc) in passing.iter_mut().enumerate() {
                let x = *acc;
                let r = if x < 0.0 { r_out } else { r_in };
                let weight = x * azimuth_factor[k] * range_factor;
                let height = height_offset + x * r;
                let ending = row[k];
                let steepest = if ending < x { ending } else { x };
                (values[k], *acc) = if k % 2 == 0 {
                    (weight, x + ending)
                } else {
                    (height, steepest)
                };
            }
            *row = values;
        }
    }
}

/// A bin plane's bins: per bin a count (a weight after the suffix pass) and a slope (a
/// height).
#[inline(always)]
fn pairs(plane: &mut [f32]) -> &mut [[f32; 2]] {
    plane.as_chunks_mut::<2>().0
}

/// Empties a bin plane: no ray, no slope (+inf, see [`Parts`]).
#[inline(always)]
fn clear_bins(plane: &mut [f32]) {
    pairs(plane).fill([0.0, f32::INFINITY]);
}

with_avx2_copy! {
/// Adds the rays of the finite points of `points` to the ray ends of `bins`, a plane with the
/// sectors of `tables`.
///
/// By [`PointChunk`]s, in two passes: every point's bin and slope, then the additions.
fn add_rays_to | add_rays_to_avx2(bins: &mut [f32], tables: &Tables<'_>, points: &StridedPoints<'_>) {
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
    let pairs = pairs(bins);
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
            if let Some([count, steepest]) = pairs.get_mut(i) {
                *count += 1.0;
                *steepest = if s < *steepest { s } else { *steepest };
            }
        }
    });
}
}
