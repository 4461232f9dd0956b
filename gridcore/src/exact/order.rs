//! The order in which exact mode casts rays: by azimuth, block by block.
//!
//! A scan stored ring by ring (KITTI's HDL-64E scans are) sweeps the grid once per ring. Cast in
//! azimuth order, the rays of all rings at one azimuth follow each other: they cross the same
//! cells near the sensor while those are still in the cache (and take the same column and row
//! steps there). The layers do not depend on the order (whole counts and minima; see
//! [`crate::parallel`]), only the time: for the first shared KITTI scan on a Zen 2 VM about a
//! tenth less, the sort included, on a lightly loaded host, and about 40 % less on a busy one
//! (`docs/performance-log.md`).
//!
//! The sort is a counting sort by sector of azimuth into caller-provided space, which takes a
//! copy of each ray's x, y and z, so that the rays then read their points in sequence.

use crate::geometry::floor_f32;
use crate::points::{PointChunk, StridedPoints, CHUNK};

/// Sectors of azimuth: 0.0055 degrees wide on average, 0.0070 at most (see [`sector`]); the
/// rays of one sector are close to parallel, and the AVX2 copy walks neighbours side by side
/// for as long as they cross the same cells (`group`), which the narrower the sectors, the
/// longer they do. (With the rays cast one by one, 1,024 sectors took about 3 % longer than
/// 4,096, and 16,384 or 65,536 no less; with the groups 65,536 took 4-6 % less than 4,096:
/// `docs/performance-log.md`, "Exact mode's sectors", "Exact mode's rays in groups".)
pub(crate) const SECTORS: usize = 65536;

/// A 32-bit word of the space the sort writes into: the mapper's `u32` scratch or `f32`
/// planes. The sort stores counts and the points' coordinates as bits.
pub(crate) trait Word: Copy {
    fn from_u32(bits: u32) -> Self;
    fn to_u32(self) -> u32;
}

impl Word for u32 {
    #[inline(always)]
    fn from_u32(bits: u32) -> Self {
        bits
    }
    #[inline(always)]
    fn to_u32(self) -> u32 {
        self
    }
}

impl Word for f32 {
    #[inline(always)]
    fn from_u32(bits: u32) -> Self {
        f32::from_bits(bits)
    }
    #[inline(always)]
    fn to_u32(self) -> u32 {
        self.to_bits()
    }
}

/// How many points one sort fits into `len` words: [`SECTORS`] counts, then three words per
/// point.
pub(crate) fn capacity(len: usize) -> usize {
    len.saturating_sub(SECTORS) / 3
}

/// The sector of the direction `(x, y)`, below [`SECTORS`], from a pseudo-angle that grows
/// with the azimuth from -90 to 270 degrees: `1 + d` for `x >= 0` and `3 - d` otherwise, with
/// `d = y / (|x| + |y|)` (a division, no arc tangent). It grows slowest on the diagonals, where
/// a sector is 8 / [`SECTORS`] radians wide. `(0, 0)` (whose ray crosses no cell) and a
/// point that is not finite get some sector.
#[inline(always)]
fn sector(x: f32, y: f32) -> u32 {
    let d = y / (x.abs() + y.abs());
    let p = if x >= 0.0 { 1.0 + d } else { 3.0 - d };
    let s = (p * (SECTORS as f32 / 4.0)).clamp(0.0, (SECTORS - 1) as f32);
    // NaN stays NaN through the clamp; `floor_f32` then gives some value, bounded here.
    floor_f32(s).min(SECTORS as u32 - 1)
}

/// Every point's sector in a chunk, or `u32::MAX` for a point that is not finite (which casts
/// no ray).
#[inline(always)]
fn sectors(c: &PointChunk, out: &mut [u32; CHUNK]) {
    for (k, s) in out.iter_mut().enumerate() {
        let at = sector(c.x[k], c.y[k]);
        *s = if c.finite(k) { at } else { u32::MAX };
    }
}

with_avx2_copy! {
/// Sorts the finite points of `views` (in all, at most [`capacity`]`(space.len())` points) by
/// sector of azimuth into `space`: its first [`SECTORS`] words take the counts, the words
/// after them each point's x, y and z, which this returns (three words per point). Points of
/// one sector keep their order. Points beyond the capacity are left out.
pub(crate) fn by_azimuth | by_azimuth_avx2<'s, 'p, W: Word>(
    views: impl Iterator<Item = StridedPoints<'p>> + Clone,
    space: &'s mut [W],
) -> &'s [W] {
    let Some((starts, out)) = space.split_at_mut_checked(SECTORS) else {
        return &[];
    };
    starts.fill(W::from_u32(0));
    let mut s = [0u32; CHUNK];
    let mut chunk = PointChunk::new();
    for view in views.clone() {
        chunk.for_each(&view, |c, _| {
            sectors(c, &mut s);
            for &q in s.iter().take(c.len) {
                if let Some(n) = starts.get_mut(q as usize) {
                    *n = W::from_u32(n.to_u32().wrapping_add(1));
                }
            }
        });
    }
    // Counts to starts, in words; past the capacity, starts stop at its end (and positions
    // fit a u32).
    let end = out.len().min(u32::MAX as usize);
    let end = end - end % 3;
    let mut total = 0usize;
    for n in starts.iter_mut() {
        let count = n.to_u32() as usize;
        *n = W::from_u32(total as u32);
        total = total.saturating_add(count.saturating_mul(3)).min(end);
    }
    for view in views {
        chunk.for_each(&view, |c, _| {
            sectors(c, &mut s);
            for (k, &q) in s.iter().enumerate().take(c.len) {
                let Some(next) = starts.get_mut(q as usize) else {
                    continue;
                };
                let at = next.to_u32() as usize;
                if let Some([x, y, z]) = out.get_mut(at..).and_then(|o| o.first_chunk_mut()) {
                    *x = W::from_u32(c.x[k].to_bits());
                    *y = W::from_u32(c.y[k].to_bits());
                    *z = W::from_u32(c.z[k].to_bits());
                    *next = W::from_u32(at as u32 + 3);
                }
            }
        });
    }
    out.get(..total).unwrap_or(&[])
}
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::{vec, vec::Vec};

    fn kitti(points: &[[f32; 4]]) -> Vec<u8> {
        points
            .iter()
            .flatten()
            .flat_map(|v| v.to_ne_bytes())
            .collect()
    }

    /// The azimuth in radians from -pi/2 up to 3 pi / 2, by the arc tangent.
    fn azimuth(x: f32, y: f32) -> f64 {
        let a = f64::from(y).atan2(f64::from(x));
        if a < -core::f64::consts::FRAC_PI_2 {
            a + 2.0 * core::f64::consts::PI
        } else {
            a
        }
    }

    /// Points all around (on the axes and diagonals too, the origin, some not finite), in a
    /// scrambled order.
    fn scene() -> Vec<[f32; 4]> {
        let mut pts = Vec::new();
        let mut state = 12345u32;
        let mut next = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / (1u32 << 24) as f32
        };
        for _ in 0..5000 {
            pts.push([next() * 120.0 - 60.0, next() * 120.0 - 60.0, -1.5, 0.2]);
        }
        for (x, y) in [
            (1.0, 0.0),
            (0.0, 1.0),
            (-0.0, -1.0),
            (-1.0, 0.0),
            (2.0, 2.0),
        ] {
            pts.push([x, y, 0.0, 0.1]);
            pts.push([-x, -y, 0.5, 0.1]);
        }
        pts.push([0.0, 0.0, 1.0, 0.5]);
        pts.insert(17, [f32::NAN, 1.0, 0.0, 0.0]);
        pts.insert(300, [3.0, f32::INFINITY, 0.0, 0.0]);
        pts.insert(301, [3.0, 1.0, 0.0, f32::NAN]);
        pts
    }

    fn triples(out: &[u32]) -> Vec<[f32; 3]> {
        out.as_chunks::<3>()
            .0
            .iter()
            .map(|t| t.map(f32::from_bits))
            .collect()
    }

    #[test]
    fn every_finite_point_once_by_azimuth() {
        let pts = scene();
        let bytes = kitti(&pts);
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        // Given as views of 7 points, into space with room to spare, left dirty before.
        let views = (0..pts.len().div_ceil(7)).map(|v| points.range(v * 7, v * 7 + 7));
        let mut space = vec![7u32; SECTORS + 3 * pts.len() + 5];
        let got = triples(by_azimuth(views, &mut space));

        let finite: Vec<[f32; 3]> = pts
            .iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .map(|p| [p[0], p[1], p[2]])
            .collect();
        let key = |p: &[f32; 3]| p.map(f32::to_bits);
        let (mut a, mut b) = (got.clone(), finite.clone());
        a.sort_by_key(key);
        b.sort_by_key(key);
        assert_eq!(a, b, "every finite point once, no other");
        // Azimuths never step back by more than a sector's width (8 / SECTORS radians, where
        // the pseudo-angle grows slowest), and points of one sector keep their order.
        let width = 8.0 / SECTORS as f64;
        let rank = |p: &[f32; 3]| finite.iter().position(|q| key(q) == key(p)).unwrap();
        for w in got.windows(2) {
            if w.iter().any(|p| p[0] == 0.0 && p[1] == 0.0) {
                continue;
            }
            let (a, b) = (azimuth(w[0][0], w[0][1]), azimuth(w[1][0], w[1][1]));
            assert!(b >= a - width, "{:?} after {:?}", w[1], w[0]);
            if sector(w[0][0], w[0][1]) == sector(w[1][0], w[1][1]) {
                assert!(rank(&w[0]) < rank(&w[1]), "order within a sector");
            }
        }
    }

    #[test]
    fn sectors_cover_the_circle_in_order() {
        // Every sector is taken by some direction, in the order of the azimuth.
        let mut last = 0;
        let mut seen = vec![false; SECTORS];
        for k in 0..200_000 {
            let a = -core::f64::consts::FRAC_PI_2 + 2.0 * core::f64::consts::PI * k as f64 / 2e5;
            let s = sector(libm::cos(a) as f32, libm::sin(a) as f32);
            assert!((s as usize) < SECTORS);
            assert!(s >= last || k == 0, "sector {s} after {last} at {a}");
            seen[s as usize] = true;
            last = s;
        }
        assert!(seen.iter().all(|&s| s), "every sector used");
        for (x, y) in [(0.0, 0.0), (f32::NAN, 1.0), (1.0, f32::INFINITY)] {
            assert!((sector(x, y) as usize) < SECTORS);
        }
    }

    #[test]
    fn f32_space_holds_the_same_and_short_space_stops_at_its_end() {
        let pts = scene();
        let bytes = kitti(&pts);
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        let mut words = vec![0u32; SECTORS + 3 * pts.len()];
        let want = by_azimuth(core::iter::once(points), &mut words).to_vec();
        let mut floats = vec![f32::NAN; SECTORS + 3 * pts.len()];
        let got: Vec<u32> = by_azimuth(core::iter::once(points), &mut floats)
            .iter()
            .map(|v| v.to_bits())
            .collect();
        assert_eq!(got, want);
        // Room for 100 points and a word: 100 points come back, each whole.
        let mut short = vec![0u32; SECTORS + 301];
        assert_eq!(capacity(short.len()), 100);
        let out = by_azimuth(core::iter::once(points), &mut short);
        assert_eq!(out.len(), 300);
        for t in triples(out) {
            assert!(pts.iter().any(|p| p[..3] == t), "{t:?} is no point's");
        }
        assert!(by_azimuth(core::iter::once(points), &mut [0u32; 10]).is_empty());
    }
}
