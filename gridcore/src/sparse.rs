//! The sparse layers (intensity, min and max detected height): every point binned into its
//! cartesian cell, the same code for both modes.

use crate::geometry::{cells_of, CELLS};
use crate::layers::ScanStats;
use crate::points::{PointChunk, StridedPoints, CHUNK};

/// The sparse layers (intensity, min / max detected height) of one scan, binned per cell. The
/// intensity sum is accumulated in f32 in the intensity plane and divided once at the end.
pub(crate) struct Sparse<'a> {
    planes: &'a mut [f32],
    counts: &'a mut [u32; CELLS],
    touched: &'a mut [u32],
    n_touched: usize,
    offset: f64,
}

impl<'a> Sparse<'a> {
    pub(crate) fn new(
        planes: &'a mut [f32],
        counts: &'a mut [u32; CELLS],
        touched: &'a mut [u32],
        n_touched: usize,
        offset: f64,
    ) -> Self {
        Self {
            planes,
            counts,
            touched,
            n_touched,
            offset,
        }
    }

    /// The sparse layers of `points`: the previous scan's cells emptied, every finite point
    /// binned, the intensity sums divided.
    pub(crate) fn compute(&mut self, points: &StridedPoints<'_>) -> ScanStats {
        self.reset();
        let stats = self.bin(points);
        self.divide();
        stats
    }

    /// [`Sparse::compute`] compiled for AVX2 ([`crate::isa`]).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    pub(crate) fn compute_avx2(&mut self, points: &StridedPoints<'_>) -> ScanStats {
        self.reset();
        let stats = self.bin_avx2(points);
        self.divide();
        stats
    }

    /// Empties the cells the previous scan touched.
    #[inline(always)]
    fn reset(&mut self) {
        // The planes as fixed-size arrays, as in `bin`: one check of a cell for all of them.
        let [int_plane, min_plane, max_plane, ..] = self.planes.as_chunks_mut::<CELLS>().0 else {
            return;
        };
        for &i in self.touched.get(..self.n_touched).unwrap_or(&[]) {
            let i = i as usize;
            if let (Some(s), Some(lo), Some(hi), Some(c)) = (
                int_plane.get_mut(i),
                min_plane.get_mut(i),
                max_plane.get_mut(i),
                self.counts.get_mut(i),
            ) {
                (*s, *lo, *hi, *c) = (f32::NAN, f32::NAN, f32::NAN, 0);
            }
        }
        self.n_touched = 0;
    }

    with_avx2_copy! {
    /// Bins every finite point: by [`PointChunk`]s, in two passes, every point's cell and
    /// height, then the additions.
    fn bin | bin_avx2(&mut self, points: &StridedPoints<'_>) -> ScanStats {
        let mut stats = ScanStats {
            points: points.len(),
            ..ScanStats::default()
        };
        let mut cell = [0u32; CHUNK];
        let mut height = [0.0f32; CHUNK];
        let offset = self.offset;
        // The planes and the count of touched cells as locals for the whole scan, each plane a
        // fixed-size array: the compiler keeps them in registers across the additions (through
        // `self` it reloads them after every store, which might change them) and checks a
        // point's cell once for all of them. The planes are always three whole ones (see
        // `split`).
        let [int_plane, min_plane, max_plane, ..] = self.planes.as_chunks_mut::<CELLS>().0 else {
            return stats;
        };
        let counts = &mut *self.counts;
        let touched = &mut *self.touched;
        let mut n_touched = self.n_touched;
        PointChunk::new().for_each(points, |c, _| {
            let (mut finite, mut inside) = (0, 0);
            cells_of(&c.x, &c.y, &mut cell);
            for (k, (cell, height)) in cell.iter_mut().zip(height.iter_mut()).enumerate() {
                let ok = c.finite(k);
                let within = *cell != u32::MAX;
                // No cell for a point that is not finite or lies outside: past the last.
                *cell = if ok { *cell } else { u32::MAX };
                *height = (offset + f64::from(c.z[k])) as f32;
                finite += usize::from(ok & (k < c.len));
                inside += usize::from(ok & within & (k < c.len));
            }
            stats.skipped_non_finite += c.len - finite;
            stats.used += inside;
            stats.outside_grid += finite - inside;
            let points = cell.iter().zip(height.iter()).zip(c.intensity.iter());
            for ((&i, &h), &intensity) in points.take(c.len) {
                let i = i as usize;
                let (Some(count), Some(s), Some(lo), Some(hi)) = (
                    counts.get_mut(i),
                    int_plane.get_mut(i),
                    min_plane.get_mut(i),
                    max_plane.get_mut(i),
                ) else {
                    continue;
                };
                let first = *count == 0;
                *count = count.saturating_add(1);
                // Without a branch on `first` (which cells repeat is data, not predictable): a
                // first point replaces the cell's NaN, chosen by bits (the compiler turns a
                // select of floats here into a branch). The sum starts from -0.0, which adds to
                // any intensity without changing it (+0.0 would turn a -0.0 into +0.0). `h` is
                // never NaN (finite point, finite offset), and then neither is a kept minimum
                // or maximum, so plain comparisons take them.
                let mask = u32::from(first).wrapping_neg();
                let pick = |kept: f32, fresh: f32| {
                    f32::from_bits((kept.to_bits() & !mask) | (fresh.to_bits() & mask))
                };
                *s = pick(*s, -0.0) + intensity;
                let (l, u) = (pick(*lo, h), pick(*hi, h));
                *lo = if h < l { h } else { l };
                *hi = if h > u { h } else { u };
                // The cell's index is always written, and kept by advancing only on a first
                // point.
                if let Some(t) = touched.get_mut(n_touched) {
                    *t = i as u32;
                    n_touched += usize::from(first);
                }
            }
        });
        self.n_touched = n_touched;
        stats
    }
    }

    /// Divides the intensity sums by the counts (once, after [`Sparse::bin`]).
    #[inline(always)]
    fn divide(&mut self) {
        // Every touched cell, without a branch on its count (which cells hold one point is
        // data, not predictable): a division by 1 gives the sum's own bits. A touched cell has
        // a count of at least 1.
        for &i in self.touched.get(..self.n_touched).unwrap_or(&[]) {
            let i = i as usize;
            if let (Some(s), Some(&c)) = (self.planes.get_mut(i), self.counts.get(i)) {
                *s /= c.max(1) as f32;
            }
        }
    }

    /// Lends the per-cell counts to `f` as space for exact mode's rays in azimuth order
    /// ([`crate::exact::order`]), before [`Sparse::compute`]: they are zero then, but for the previous
    /// scan's touched cells, which its reset empties. `f` returns how many leading values it
    /// wrote; they are zeroed again.
    pub(crate) fn with_ray_space(&mut self, f: impl FnOnce(&mut [u32; CELLS]) -> usize) {
        let written = f(self.counts);
        if let Some(c) = self.counts.get_mut(..written.min(CELLS)) {
            c.fill(0);
        }
    }

    /// Number of cells the scan touched.
    pub(crate) fn touched(&self) -> usize {
        self.n_touched
    }
}
