//! Exact mode's dense layers: every ray traversed cell by cell in the cartesian grid
//! (Amanatides-Woo, [`walk`](walk::walk_from)), the points taken in azimuth order ([`order`])
//! so that neighbouring rays, which cross many of the same cells, follow each other.
//! The rays are set up and cast in batches ([`Batch`]); the AVX2 copy walks neighbouring rays
//! side by side while they cross the same cells (`group`).
//!
//! The sparse layers are not here: both modes bin them alike (`crate::sparse`).

#[cfg(target_arch = "x86_64")]
mod group;
#[cfg(all(target_arch = "x86_64", not(target_feature = "avx512f")))]
mod lanes;
#[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
#[path = "lanes512.rs"]
mod lanes;
pub(crate) mod order;
mod walk;

use crate::geometry::CELLS;
use crate::points::StridedPoints;
use order::Word;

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
pub(crate) const POINTS_PER_PASS: usize = 1 << 31;

/// [`exact_rays`] and [`exact_rays_in_passes`], and their AVX2 copies (see [`crate::isa`]):
/// each copy sorts with [`order::by_azimuth`] and casts with [`cast`] of its own instruction
/// set (the same bits).
macro_rules! exact_passes {
    ($(#[$m:meta])* fn $rays:ident, $passes:ident($by_azimuth:ident, $cast:ident)) => {
        /// The rays of the finite points of `points` into the exact dense planes `obs` and `minh`,
        /// whatever they held: as [`GridMapper::compute_exact`](crate::GridMapper::compute_exact)
        /// computes them. `space` takes the points sorted by azimuth; returns how many of its
        /// leading values were written.
        $(#[$m])*
        pub(crate) fn $rays(
            points: &StridedPoints<'_>,
            obs: &mut [f32],
            minh: &mut [f32],
            offset: f64,
            space: &mut [u32; CELLS],
        ) -> usize {
            $passes(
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
        /// The rays go in blocks of at most [`order::capacity`]`(CELLS)` points (145,321), each
        /// sorted by azimuth into `space` first ([`order`]): the views' points in order, as many
        /// whole views (or pieces of one) as fit.
        ///
        /// While the rays are added, the observability plane holds each cell's count as the bits of
        /// a `u32` (an integer increment is one instruction, against a load, an addition and a
        /// store); the last pass over the planes turns the counts into floats.
        $(#[$m])*
        pub(crate) fn $passes<'p, W: Word>(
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
            // height is NaN: finite points and offset); a cell that no ray passed gets its NaN at
            // the end, from its count. A count of 0 is the bits of 0.0.
            obs.fill(0.0);
            minh.fill(f32::INFINITY);
            let per_pass = per_pass.max(1);
            // At least 1: CELLS is far above SECTORS.
            let block = order::capacity(CELLS).min(per_pass);
            // The views in pieces of at most a block.
            let mut pieces = views.flat_map(move |v| {
                (0..v.len().div_ceil(block)).map(move |k| v.range(k * block, (k + 1) * block))
            });
            // Points whose rays were added since the counts were last saturated (at most
            // `per_pass`).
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
                let sorted = order::$by_azimuth(pieces.clone().take(k), space);
                written = written.max(order::SECTORS + sorted.len());
                $cast(sorted.as_chunks::<3>().0, obs, minh, offset);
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
    };
}

exact_passes! {
    fn exact_rays, exact_rays_in_passes(by_azimuth, cast)
}

exact_passes! {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    fn exact_rays_avx2, exact_rays_in_passes_avx2(by_azimuth_avx2, cast_avx2)
}

/// Adds the rays to the points of `rays` (x, y, z, as bits) to the planes. Not inlined:
/// inlined where the planes' length is a constant (the mapper's split storage), the walk
/// compiled to other registers and addressing, and ran slower
/// (`docs/performance-log.md`, "Exact mode's cast, not inlined").
#[inline(never)]
fn cast<W: Word>(rays: &[[W; 3]], obs: &mut [f32], minh: &mut [f32], offset: f64) {
    // One length for both, so that one bounds check per cell covers both.
    let n = obs.len().min(minh.len());
    let (Some(obs), Some(minh)) = (obs.get_mut(..n), minh.get_mut(..n)) else {
        return;
    };
    let xyz = |r: &[W; 3]| r.map(|v| f32::from_bits(v.to_u32()));
    for chunk in rays.chunks(Batch::LEN) {
        let batch = Batch::new(chunk.iter().map(xyz));
        // Heights relative to the sensor (offset 0, the default) skip the addition.
        if offset == 0.0 {
            batch.cast::<true>(obs, minh, offset);
        } else {
            batch.cast::<false>(obs, minh, offset);
        }
    }
}

/// [`cast`] compiled for AVX2 ([`crate::isa`]), with the rays cast in groups of neighbours
/// side by side in vectors ([`group`]): the same planes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
#[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
#[inline(never)]
fn cast_avx2<W: Word>(rays: &[[W; 3]], obs: &mut [f32], minh: &mut [f32], offset: f64) {
    let n = obs.len().min(minh.len());
    let (Some(obs), Some(minh)) = (obs.get_mut(..n), minh.get_mut(..n)) else {
        return;
    };
    let xyz = |r: &[W; 3]| r.map(|v| f32::from_bits(v.to_u32()));
    for chunk in rays.chunks(Batch::LEN) {
        let batch = group::Batch::new(chunk.iter().map(xyz));
        if offset == 0.0 {
            batch.cast::<true>(obs, minh, offset);
        } else {
            batch.cast::<false>(obs, minh, offset);
        }
    }
}

/// Up to [`Batch::LEN`] rays, set up together and cast down first.
///
/// Set up one by one, each ray's set-up (three divisions and the casts to columns and rows)
/// was a chain of latencies that stood between the end of one walk (a mispredicted loop exit)
/// and the start of the next; set up beforehand for a batch, they are computed in vectors and
/// the walks follow each other. The rays down go first, then the others: which of the two
/// traversals a ray takes is then not a branch per ray (the order of the rays does not change
/// the planes: whole counts and minima). `docs/performance-log.md`, "Exact mode's rays set
/// up in batches".
struct Batch {
    set_up: walk::Rays,
    z: [f32; Batch::LEN],
    /// The indices of the rays down from the front (`..down`), of the others from the back
    /// (`up..`).
    order: [u8; Batch::LEN],
    down: usize,
    up: usize,
}

impl Batch {
    const LEN: usize = walk::Rays::LEN;

    /// The batch of the points `xyz` (at most [`Batch::LEN`]; those beyond are left out; the
    /// rest of the batch is set up for the sensor's origin and not cast).
    #[inline(always)]
    fn new(xyz: impl Iterator<Item = [f32; 3]>) -> Self {
        let mut x = [0.0f32; Self::LEN];
        let mut y = [0.0f32; Self::LEN];
        let mut z = [0.0f32; Self::LEN];
        let mut order = [0u8; Self::LEN];
        let (mut down, mut up) = (0usize, Self::LEN);
        let points = (0u8..).zip(xyz).zip(x.iter_mut().zip(&mut y).zip(&mut z));
        for ((k, [px, py, pz]), ((x, y), h)) in points {
            (*x, *y, *h) = (px, py, pz);
            // `z + 0.0 < 0.0` in f64, the test of the traversal down.
            if pz < 0.0 {
                order[down] = k;
                down += 1;
            } else {
                up -= 1;
                order[up] = k;
            }
        }
        Self {
            set_up: walk::Rays::new(&x, &y),
            z,
            order,
            down,
            up,
        }
    }

    /// Adds the rays to the planes (see [`add_ray`]).
    #[inline(always)]
    fn cast<const ZERO_OFFSET: bool>(&self, obs: &mut [f32], minh: &mut [f32], offset: f64) {
        let (downs, others) = (&self.order[..self.down], &self.order[self.up..]);
        for &k in downs {
            let k = usize::from(k);
            add_ray::<ZERO_OFFSET, true>(&self.set_up.get(k), self.z[k], obs, minh, offset);
        }
        for &k in others {
            let k = usize::from(k);
            add_ray::<ZERO_OFFSET, false>(&self.set_up.get(k), self.z[k], obs, minh, offset);
        }
    }
}

/// Adds the ray from the sensor to `(x, y, z)` alone (the batches of [`cast`] give the same
/// bits).
#[cfg(test)]
fn ray<const ZERO_OFFSET: bool>(
    x: f32,
    y: f32,
    z: f32,
    obs: &mut [f32],
    minh: &mut [f32],
    offset: f64,
) {
    let r = walk::prepare(x, y);
    if z < 0.0 {
        add_ray::<ZERO_OFFSET, true>(&r, z, obs, minh, offset);
    } else {
        add_ray::<ZERO_OFFSET, false>(&r, z, obs, minh, offset);
    }
}

/// Adds the ray `r` to a point at height `z`: one transmission and its lowest height in every
/// cell it passes. `DOWN` where `z < 0`: then a cell's lowest height is at its exit, else at
/// its entry (one traversal per case, so that neither tests the sign per cell).
/// `ZERO_OFFSET` where `offset` is 0.0: then the height is `z * t` rounded to f32, without
/// adding the offset, and the same bits. (`offset + p` differs from `p` only for `p = -0.0`,
/// which does not occur: `z + 0.0` is never -0.0, and going down, the parameter is a cell's
/// exit, above 0, whose product with an f32 is never too small for an f64.)
#[inline(always)]
fn add_ray<const ZERO_OFFSET: bool, const DOWN: bool>(
    r: &walk::Ray,
    z: f32,
    obs: &mut [f32],
    minh: &mut [f32],
    offset: f64,
) {
    add_ray_from::<ZERO_OFFSET, DOWN>(r, r.start(), z, obs, minh, offset);
}

/// [`add_ray`] from the state `s` of the ray's walk on.
#[inline(always)]
fn add_ray_from<const ZERO_OFFSET: bool, const DOWN: bool>(
    r: &walk::Ray,
    s: walk::State,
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
    if DOWN {
        walk::walk_from(r, s, |i, _, t_exit| add(i, t_exit));
    } else {
        walk::walk_from(r, s, |i, t_entry, _| add(i, t_entry));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
