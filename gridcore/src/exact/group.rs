//! Rays walked side by side while they cross the same cells: exact mode's AVX2 copy (and
//! AVX-512, where the build has it).
//!
//! Rays of nearly the same azimuth (neighbours in [`super::order`]'s order: the points of one
//! sector, 0.0055 degrees wide on average) leave the sensor's cell together and cross the same
//! cells until a border passes between them or one reaches its point's column or row. While
//! every ray of a group takes the same step (a column, a row, or both at a corner), the group
//! takes it once for all of them: their border parameters advance in one vector, their heights
//! in the cell are computed side by side, and the cell takes the group's count and the lowest
//! of their heights in one update. Where a border passes between the rays at a cell corner
//! (some cross the column border first, the others the row border, and each crosses the other
//! border next), the group takes both steps at once and goes on together from the cell
//! diagonally on ([`Group::straddle`]). A ray whose step differs from the others' in any other
//! way (the most that step alike stay), or whose next step is its last before its point's
//! column or row, leaves the group: its walk goes on alone from where it stands
//! ([`super::walk::walk_from`]). Each lane's parameters are the same sums in the same order as
//! the ray's alone, so every ray visits the same cells with the same entries and exits, and the
//! planes are those of the rays cast one by one (whole counts and minima, whatever the order).
//! A group's rays are neighbours of about the same length ([`WINDOW`]), so that they leave it
//! at about the same cell.
//!
//! A group has [`LANES`] rays: four, the f64 lanes of an AVX2 vector, or eight in a build for a
//! CPU with AVX-512 (`-C target-cpu=native` on one), one AVX-512 vector (`super::lanes`).
//!
//! On `scan_000.bin` (the peers' KITTI scan) about nine tenths of the cells that rays cross are
//! crossed in groups, by 3.6 rays a step (6.2 with eight lanes). `docs/performance-log.md`,
//! "Exact mode's rays in groups" and "Groups across corners".

use super::lanes::{F64s, Mask, LANES};
use super::walk::{self, Ray, State};
use crate::geometry::{COLS, SENSOR_CELL};

/// Rays with fewer steps to their point's column and row walk alone: a group's set-up and a
/// ray's leaving it cost more than such a ray's steps gain together.
const MIN_STEPS: u64 = 16;

/// The long rays go into groups by length within windows of this many neighbours (in the
/// sectors' order): a group's rays then end nearer together, and fewer of its cells are
/// crossed by its last ray alone. A wider window spreads a group's azimuths, and more groups
/// part where a border passes between their rays.
const WINDOW: usize = 4 * LANES;

/// Rays set up at a time.
const BATCH: usize = walk::Rays::LEN;

// The windows' keys hold a ray's place in its batch in their low 5 bits.
const _: () = assert!(BATCH <= 32 && WINDOW <= BATCH);

/// The lanes of `m`, lowest first.
#[inline(always)]
fn lanes(mut m: u32) -> impl Iterator<Item = usize> {
    core::iter::from_fn(move || {
        (m != 0).then(|| {
            let l = m.trailing_zeros() as usize;
            m &= m - 1;
            l
        })
    })
}

/// Up to [`BATCH`] rays, set up together.
pub(super) struct Batch {
    set_up: walk::Rays,
    z: [f32; BATCH],
    len: usize,
}

impl Batch {
    /// The batch of the points `xyz` (at most [`BATCH`]; those beyond are left out; the rest
    /// of the batch is set up for the sensor's origin and not cast).
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    #[inline]
    pub(super) fn new(xyz: impl Iterator<Item = [f32; 3]>) -> Self {
        let mut x = [0.0f32; BATCH];
        let mut y = [0.0f32; BATCH];
        let mut z = [0.0f32; BATCH];
        let mut len = 0;
        for (k, [px, py, pz]) in xyz.take(BATCH).enumerate() {
            (x[k], y[k], z[k]) = (px, py, pz);
            len = k + 1;
        }
        Self {
            set_up: walk::Rays::new(&x, &y),
            z,
            len,
        }
    }

    /// Adds the rays to the planes (`ZERO_OFFSET` as in [`super::add_ray`]): the short ones
    /// alone, those down first, then the others [`LANES`] neighbours at a time.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    #[inline]
    pub(super) fn cast<const ZERO_OFFSET: bool>(
        &self,
        obs: &mut [f32],
        minh: &mut [f32],
        offset: f64,
    ) {
        // The long rays from the front of `long`; the short ones down from the front of
        // `short`, the others from its back (without a branch per ray).
        let mut long = [0u8; BATCH];
        let mut short = [0u8; BATCH];
        let (mut n_long, mut down, mut up) = (0usize, 0usize, BATCH);
        // Each ray's steps to its point's column and row: its length, for the windows' order.
        let mut steps = [0u64; BATCH];
        for (k, len) in steps.iter_mut().enumerate().take(self.len) {
            let [cols, rows] = self.set_up.get(k).start().n;
            *len = cols + rows;
            let is_long = cols != 0 && rows != 0 && cols + rows >= MIN_STEPS;
            let is_down = self.z[k] < 0.0;
            // In bounds: before ray `k`, `n_long <= k` and `down < up`.
            long[n_long % BATCH] = k as u8;
            short[down % BATCH] = k as u8;
            short[(up - 1) % BATCH] = k as u8;
            n_long += usize::from(is_long);
            down += usize::from(!is_long & is_down);
            up -= usize::from(!is_long & !is_down);
        }
        for &k in &short[..down] {
            let (k, z) = (usize::from(k), self.z[usize::from(k)]);
            super::add_ray::<ZERO_OFFSET, true>(&self.set_up.get(k), z, obs, minh, offset);
        }
        for &k in &short[up..] {
            let (k, z) = (usize::from(k), self.z[usize::from(k)]);
            super::add_ray::<ZERO_OFFSET, false>(&self.set_up.get(k), z, obs, minh, offset);
        }
        // Each window of neighbours by length, so that a group's rays end nearer together:
        // each ray goes to its rank, the number of keys below its own (its length, then its
        // place in the batch in the low 5 bits, so the keys are distinct; the window's unused
        // keys are above all), which compiles to vector compares without a branch.
        for w in long[..n_long].chunks_mut(WINDOW) {
            let mut key = [u32::MAX; WINDOW];
            for (key, &k) in key.iter_mut().zip(w.iter()) {
                let len = steps[usize::from(k)].min(1 << 26) as u32;
                *key = len << 5 | u32::from(k);
            }
            let mut sorted = [0u8; WINDOW];
            for &own in &key[..w.len()] {
                let rank = key.iter().filter(|&&other| other < own).count();
                sorted[rank % WINDOW] = (own & 31) as u8;
            }
            w.copy_from_slice(&sorted[..w.len()]);
        }
        for g in long[..n_long].chunks(LANES) {
            let mut rays = [self.set_up.get(0); LANES];
            let mut z = [0.0f32; LANES];
            for (l, &k) in g.iter().enumerate() {
                rays[l] = self.set_up.get(usize::from(k));
                z[l] = self.z[usize::from(k)];
            }
            let live = (1u32 << g.len()) - 1;
            cast_group::<ZERO_OFFSET>(&rays, &z, live, obs, minh, offset);
        }
    }
}

/// A group's lanes: per lane the next column and row borders' parameters (`t[0]`, `t[1]`),
/// their deltas, the last border's parameter, the height's factor (+inf for a lane outside
/// the group, so that its height never counts), and which lanes take the height at a cell's
/// exit (rays down, and the lanes outside).
struct Group {
    t: [F64s; 2],
    d: [F64s; 2],
    entry: F64s,
    zf: F64s,
    at_exit: Mask,
}

impl Group {
    /// The lanes' heights in a cell they enter at the parameters `entry` and leave at `exit`:
    /// at the entry for rays up, at the exit for rays down (and for the lanes outside the
    /// group, whose heights are +inf), before rounding to f32.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    #[inline]
    fn heights<const ZERO_OFFSET: bool>(&self, entry: F64s, exit: F64s, offset: f64) -> F64s {
        let p = self.zf.mul(entry.select(exit, self.at_exit));
        if ZERO_OFFSET {
            p
        } else {
            F64s::splat(offset).add(p)
        }
    }

    /// The lowest of the lanes' heights at their entries (rays up) or at the borders `exit`
    /// (rays down), rounded to f32 and taken as the walk takes them.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    #[inline]
    fn lowest<const ZERO_OFFSET: bool>(&self, exit: F64s, offset: f64) -> f32 {
        self.heights::<ZERO_OFFSET>(self.entry, exit, offset)
            .lowest_f32()
    }

    /// The lanes whose next border is along the columns (`A` = 0) or the rows (1).
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    #[inline]
    fn next_along<const A: usize>(&self) -> u32 {
        self.t[A].lt(self.t[1 - A]).bits()
    }

    /// A step along axis `A` (0: columns, 1: rows; both at a corner) for every lane.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    #[inline]
    fn step(&mut self, [col, row]: [bool; 2]) {
        self.entry = if col { self.t[0] } else { self.t[1] };
        if col {
            self.t[0] = self.t[0].add(self.d[0]);
        }
        if row {
            self.t[1] = self.t[1].add(self.d[1]);
        }
    }

    /// One step along axis `A` (0: columns, 1: rows) of every lane of `active`, if each one's
    /// next border is along `A` and `free[A]` steps are left: cell `index` gets their `count`
    /// and lowest height, and `index` moves by `step`. Whether the step was taken.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn step_along<const ZERO_OFFSET: bool, const A: usize>(
        &mut self,
        active: u32,
        free: &mut [u64; 2],
        index: &mut usize,
        step: isize,
        count: u32,
        obs: &mut [f32],
        minh: &mut [f32],
        offset: f64,
    ) -> bool {
        if self.next_along::<A>() & active != active || free[A] == 0 {
            return false;
        }
        free[A] -= 1;
        add(
            *index,
            count,
            self.lowest::<ZERO_OFFSET>(self.t[A], offset),
            obs,
            minh,
        );
        self.step([A == 0, A == 1]);
        *index = index.wrapping_add_signed(step);
        true
    }

    /// Whether the lanes `col` (next border along the columns) and `row` (along the rows)
    /// straddle a cell corner: each lane of `col`, one column on, has its next border along
    /// the rows, and each of `row`, one row on, along the columns, so that both reach the
    /// cell diagonally on after two steps.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    #[inline]
    fn straddles(&self, col: u32, row: u32) -> bool {
        let col_then_row = self.t[1].lt(self.t[0].add(self.d[0])).bits();
        let row_then_col = self.t[0].lt(self.t[1].add(self.d[1])).bits();
        col_then_row & col == col && row_then_col & row == row
    }

    /// The two steps of lanes that [straddle](Self::straddles) a corner from cell `index`:
    /// the lanes `col` a column and then a row, those of `row` a row and then a column. Each
    /// lane's cells, entries and exits are those of its walk alone: it leaves `index` at the
    /// smaller of its border parameters (the border it crosses first) and leaves the cell in
    /// between at the larger, and both parameters advance once. `index` moves diagonally by
    /// `steps`.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn straddle<const ZERO_OFFSET: bool>(
        &mut self,
        [col, row]: [u32; 2],
        index: &mut usize,
        [s0, s1]: [isize; 2],
        obs: &mut [f32],
        minh: &mut [f32],
        offset: f64,
    ) {
        let [t0, t1] = self.t;
        // No lane of `col | row` is at a corner (t0 == t1), so these are plain choices.
        let first = t0.min(t1);
        let second = t0.max(t1);
        let count = (col | row).count_ones();
        add(
            *index,
            count,
            self.lowest::<ZERO_OFFSET>(first, offset),
            obs,
            minh,
        );
        let p = self.heights::<ZERO_OFFSET>(first, second, offset);
        let inf = F64s::splat(f64::INFINITY);
        let along_col = t0.lt(t1);
        let (by_col, by_row) = (index.wrapping_add_signed(s0), index.wrapping_add_signed(s1));
        let p_col = inf.select(p, along_col);
        let p_row = p.select(inf, along_col);
        add(by_col, col.count_ones(), p_col.lowest_f32(), obs, minh);
        add(by_row, row.count_ones(), p_row.lowest_f32(), obs, minh);
        self.t = [t0.add(self.d[0]), t1.add(self.d[1])];
        self.entry = second;
        *index = index.wrapping_add_signed(s0).wrapping_add_signed(s1);
    }

    /// The lanes outside `active` count no more: height factor +inf, the height taken at the
    /// exit (never 0: a border parameter is positive), so that their heights are +inf.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    #[inline]
    fn retire_all_but(&mut self, active: u32) {
        let gone = Mask::from_bits(!active);
        self.zf = self.zf.select(F64s::splat(f64::INFINITY), gone);
        self.at_exit = self.at_exit.or(gone);
    }
}

/// `count` transmissions and the height `lowest` into cell `index`.
#[inline(always)]
fn add(index: usize, count: u32, lowest: f32, obs: &mut [f32], minh: &mut [f32]) {
    if let (Some(o), Some(m)) = (obs.get_mut(index), minh.get_mut(index)) {
        *o = f32::from_bits(o.to_bits().wrapping_add(count));
        let kept = *m;
        *m = if lowest < kept { lowest } else { kept };
    }
}

/// Walks the rays `rays[l]` to heights `z[l]` of the lanes `live` together while they cross
/// the same cells, and each on alone from where it leaves the group: one transmission and the
/// lowest height of each ray in every cell it passes.
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
#[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
#[inline]
fn cast_group<const ZERO_OFFSET: bool>(
    rays: &[Ray; LANES],
    z: &[f32; LANES],
    live: u32,
    obs: &mut [f32],
    minh: &mut [f32],
    offset: f64,
) {
    let first = live.trailing_zeros() as usize % LANES;
    let step = rays[first].step;
    let s = rays.map(|r| r.start());
    let mut g = Group {
        t: [
            F64s::from_fn(|l| s[l].t_max[0]),
            F64s::from_fn(|l| s[l].t_max[1]),
        ],
        d: [
            F64s::from_fn(|l| rays[l].t_delta[0]),
            F64s::from_fn(|l| rays[l].t_delta[1]),
        ],
        entry: F64s::splat(0.0),
        zf: F64s::from_fn(|l| f64::from(z[l]) + 0.0),
        // Going down, a cell's lowest height is at its exit, else at its entry.
        at_exit: F64s::from_fn(|l| f64::from(z[l])).lt(F64s::splat(0.0)),
    };
    // The steps each lane has left along each axis before its point's column or row, at the
    // start; the group's steps along each.
    let left = [s.map(|s| s.n[0]), s.map(|s| s.n[1])];
    let mut taken = [0u64; 2];
    // A group steps the same way on both axes, and only where the fast loop of the walk would
    // (neither the point's column nor its row reached).
    let joins = |l: usize| rays[l].step == step && left[0][l] != 0 && left[1][l] != 0;
    let mut active = live & (0..LANES).fold(0, |m, l| m | u32::from(joins(l)) << l);
    let mut out = live & !active;
    g.retire_all_but(active);
    let steps = [step[0] as isize, step[1] as isize * COLS as isize];
    let mut index = SENSOR_CELL.linear();
    loop {
        if out != 0 {
            let (t0, t1, entry) = (g.t[0].to_array(), g.t[1].to_array(), g.entry.to_array());
            for l in lanes(out) {
                let state = State {
                    index,
                    t_entry: entry[l],
                    t_max: [t0[l], t1[l]],
                    n: [left[0][l] - taken[0], left[1][l] - taken[1]],
                };
                if z[l] < 0.0 {
                    super::add_ray_from::<ZERO_OFFSET, true>(
                        &rays[l], state, z[l], obs, minh, offset,
                    );
                } else {
                    super::add_ray_from::<ZERO_OFFSET, false>(
                        &rays[l], state, z[l], obs, minh, offset,
                    );
                }
            }
            active &= !out;
            g.retire_all_but(active);
        }
        if active.count_ones() < 2 {
            if active == 0 {
                return;
            }
            out = active;
            continue;
        }
        let count = active.count_ones();
        // Steps along each axis before one is some lane's last before its point's column or
        // row (at least one: a lane whose next step is its last has left, below).
        let mut free = [u64::MAX; 2];
        for l in lanes(active) {
            for a in 0..2 {
                free[a] = free[a].min(left[a][l] - taken[a] - 1);
            }
        }
        let free_at_start = free;
        loop {
            let (f, i) = (&mut free, &mut index);
            if !(g.step_along::<ZERO_OFFSET, 0>(active, f, i, steps[0], count, obs, minh, offset)
                || g.step_along::<ZERO_OFFSET, 1>(active, f, i, steps[1], count, obs, minh, offset))
            {
                break;
            }
        }
        for a in 0..2 {
            taken[a] += free_at_start[a] - free[a];
        }
        let col = g.next_along::<0>() & active;
        let row = g.next_along::<1>() & active;
        let corner = active & !(col | row);
        let last =
            |a: usize| lanes(active).fold(0, |m, l| m | u32::from(left[a][l] - taken[a] == 1) << l);
        if col == active || row == active {
            // A lane's next step is its last before its point's column or row: it finishes
            // alone (that step's exit is clamped to the point).
            out = last(if col == active { 0 } else { 1 });
            continue;
        }
        if corner == active {
            // A corner for every lane: diagonally (the walk's tie rule).
            out = last(0) | last(1);
            if out != 0 {
                continue;
            }
            add(
                index,
                count,
                g.lowest::<ZERO_OFFSET>(g.t[0], offset),
                obs,
                minh,
            );
            g.step([true, true]);
            taken = [taken[0] + 1, taken[1] + 1];
            index = index
                .wrapping_add_signed(steps[0])
                .wrapping_add_signed(steps[1]);
            continue;
        }
        if corner == 0 && free[0] != 0 && free[1] != 0 && g.straddles(col, row) {
            // The lanes pass on either side of a corner: two steps each, together again after.
            g.straddle::<ZERO_OFFSET>([col, row], &mut index, steps, obs, minh, offset);
            taken = [taken[0] + 1, taken[1] + 1];
            out = 0;
            continue;
        }
        // Lanes that step differently: the most that step alike stay.
        let keep = [col, row, corner]
            .into_iter()
            .max_by_key(|m| m.count_ones())
            .unwrap_or(0);
        out = active & !keep;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_of_a_mask() {
        assert_eq!(lanes(0b1010).collect::<std::vec::Vec<_>>(), [1, 3]);
        assert_eq!(lanes(0).count(), 0);
    }
}
