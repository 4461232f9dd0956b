//! Exact ray casting: a cartesian cell traversal (Amanatides-Woo) of each ray's xy projection.
//!
//! The traversal runs in the continuous grid coordinates of [`crate::geometry::grid_coords`], in
//! f64, so that the ray's last cell is exactly the cell that [`crate::geometry::cell_of`] gives
//! the point.
//!
//! Step rule: from the sensor's cell, the walk steps into the neighbouring cell whose border
//! the ray crosses first (the smaller of the next column and row borders' parameters), but never
//! past the point's column or row: once in one of them it steps along the other only, until it
//! reaches the point's cell (not visited) or leaves the grid. A visited cell's entry is the
//! parameter of the border last crossed (the larger, where both were), its exit the smaller of
//! the next borders' parameters, clamped to the point (1).
//!
//! Tie rule: where the projection passes exactly through a cell corner (both borders crossed at
//! the same f64 parameter), the traversal steps diagonally: the two cells that only touch the
//! corner are crossed with zero length and are not transmissions.

use crate::geometry::{grid_coords, COLS, ROWS, SENSOR_CELL};

/// Grid coordinates of the sensor origin.
#[inline(always)]
fn origin() -> (f64, f64) {
    grid_coords(0.0, 0.0)
}

/// The smaller of two border parameters, by a plain comparison (they are never NaN).
#[inline(always)]
fn min(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

/// The larger of two border parameters (see [`min`]).
#[inline(always)]
fn max(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// [`prepare`], then [`walk`]: one ray alone.
#[cfg(test)]
fn trace(px: f32, py: f32, visit: impl FnMut(usize, f64, f64)) {
    walk(&prepare(px, py), visit);
}

/// A ray's walk set up by [`prepare`] for [`walk_from`]: the first border parameters and
/// their deltas along the columns and the rows, the directions (+1 or -1) and the point's
/// column and row (clamped to one past either edge).
#[derive(Clone, Copy)]
pub(crate) struct Ray {
    pub(crate) t_max: [f64; 2],
    pub(crate) t_delta: [f64; 2],
    pub(crate) step: [i32; 2],
    pub(crate) end: [i32; 2],
}

/// The set-up of the walk of the ray to `(px, py)` (finite): no branch, so that a loop over
/// many rays computes them in vectors ([`Rays`]).
#[inline(always)]
pub(crate) fn prepare(px: f32, py: f32) -> Ray {
    let (u0, v0) = origin();
    let (u1, v1) = grid_coords(f64::from(px), f64::from(py));
    // Only used to stop stepping past the point's row / column, which lie in the grid or
    // beyond its edge: clamped to one past either edge, which changes no comparison with a
    // column or row of the grid.
    let end = [floor_within(u1, COLS), floor_within(v1, ROWS)];
    let (t_col, d_col, s_col) = axis(u0, u1, SENSOR_CELL.col);
    let (t_row, d_row, s_row) = axis(v0, v1, SENSOR_CELL.row);
    Ray {
        t_max: [t_col, t_row],
        t_delta: [d_col, d_row],
        step: [s_col, s_row],
        end,
    }
}

/// Along one axis, from `a0` in cell `cell` to `a1`: the parameter of the first border, the
/// parameter's delta per cell and the direction. Infinite parameters along an axis the ray
/// does not move on.
#[inline(always)]
fn axis(a0: f64, a1: f64, cell: usize) -> (f64, f64, i32) {
    let d = a1 - a0;
    let up = d > 0.0;
    let border = if up { cell + 1 } else { cell } as f64;
    let t = (border - a0) / d;
    // 1 / |0| is +inf already; the border's parameter needs the select (-inf or NaN else).
    let t = if d == 0.0 { f64::INFINITY } else { t };
    (t, 1.0 / d.abs(), if up { 1 } else { -1 })
}

/// The set-ups of up to [`Rays::LEN`] rays, field by field (so that the loop that computes
/// them is compiled to vectors).
pub(crate) struct Rays {
    t_max: [[f64; 2]; Rays::LEN],
    t_delta: [[f64; 2]; Rays::LEN],
    step: [[i32; 2]; Rays::LEN],
    end: [[i32; 2]; Rays::LEN],
}

impl Rays {
    /// Rays set up at a time.
    pub(crate) const LEN: usize = 32;

    /// The set-ups of the rays to the points `(x[k], y[k])` (finite).
    #[inline(always)]
    pub(crate) fn new(x: &[f32; Self::LEN], y: &[f32; Self::LEN]) -> Self {
        let mut r = Self {
            t_max: [[0.0; 2]; Self::LEN],
            t_delta: [[0.0; 2]; Self::LEN],
            step: [[0; 2]; Self::LEN],
            end: [[0; 2]; Self::LEN],
        };
        for k in 0..Self::LEN {
            let p = prepare(x[k], y[k]);
            r.t_max[k] = p.t_max;
            r.t_delta[k] = p.t_delta;
            r.step[k] = p.step;
            r.end[k] = p.end;
        }
        r
    }

    /// The set-up of ray `k`.
    #[inline(always)]
    pub(crate) fn get(&self, k: usize) -> Ray {
        let k = k.min(Self::LEN - 1);
        Ray {
            t_max: self.t_max[k],
            t_delta: self.t_delta[k],
            step: self.step[k],
            end: self.end[k],
        }
    }
}

/// [`walk_from`] the ray's start: the whole walk.
#[cfg(test)]
pub(crate) fn walk(r: &Ray, visit: impl FnMut(usize, f64, f64)) {
    walk_from(r, r.start(), visit);
}

/// Where a walk ([`walk_from`]) stands between two steps: the cell, the last border's
/// parameter, the next borders' parameters and the column and row steps left before the
/// point's column and row.
#[derive(Clone, Copy)]
pub(crate) struct State {
    pub(crate) index: usize,
    pub(crate) t_entry: f64,
    pub(crate) t_max: [f64; 2],
    pub(crate) n: [u64; 2],
}

impl Ray {
    /// The state of the walk before its first step, in the sensor's cell.
    #[inline(always)]
    pub(crate) fn start(&self) -> State {
        let [end_col, end_row] = self.end;
        State {
            index: SENSOR_CELL.linear(),
            t_entry: 0.0,
            t_max: self.t_max,
            n: [
                i64::from(end_col).abs_diff(SENSOR_CELL.col as i64),
                i64::from(end_row).abs_diff(SENSOR_CELL.row as i64),
            ],
        }
    }
}

/// Calls `visit(index, t_entry, t_exit)` for every cell the xy projection of the ray from the
/// sensor origin to the point that `r` was [set up](prepare) for transmits through, in order
/// from the sensor outwards, from the state `s` on (the ray's [start](Ray::start), or a state
/// its walk passed through: the cells from there). `t` is the ray parameter in `[0, 1]` (0 at
/// the sensor, 1 at the point). The cell holding the point is not visited (so a point in the
/// sensor's cell, or with no xy extent, crosses none: no step is left on either axis); a ray
/// whose point is outside the grid is followed to the grid border.
///
/// The border parameters are never NaN (positive, or infinite along an axis the ray does not
/// move on), so plain comparisons give their minimum and maximum.
#[inline(always)]
pub(crate) fn walk_from(r: &Ray, s: State, mut visit: impl FnMut(usize, f64, f64)) {
    let Ray {
        t_max: _,
        t_delta: [t_delta_col, t_delta_row],
        step: [step_col, step_row],
        end: [end_col, end_row],
    } = *r;
    let State {
        mut index,
        mut t_entry,
        t_max: [mut t_max_col, mut t_max_row],
        n: [mut n_col, mut n_row],
    } = s;
    // The stops: the point's column and row, within -1..=COLS and -1..=ROWS already.
    let (stop_col, stop_row) = (i64::from(end_col), i64::from(end_row));
    let (step_col, step_row) = (i64::from(step_col), i64::from(step_row));
    let step_col_index = step_col as isize;
    let step_row_index = step_row as isize * COLS as isize;
    let mut col = SENSOR_CELL.col as i64;
    let mut row = SENSOR_CELL.row as i64;
    let cols_left = stop_col.abs_diff(col);
    let rows_left = stop_row.abs_diff(row);

    // The fast loop, for the steps before the ray reaches the point's column or row (or the
    // grid border, which the clamped ends stand for): there the step rule's choice is the
    // border parameters' order alone, no step leaves the grid and no cell is the point's.
    // (Where the end lies outside the grid, the loop stops when the ray leaves it, where the
    // walk ends: the check after this loop.)
    // The loop counts the column and row steps left before the stops rather than comparing
    // each step's column and row with them: one decrement and test per step, and neither the
    // column, the row nor their steps take a register in the loop. It makes the step choice
    // first and then visits the cell with its exit known: the smaller border parameter
    // (either, where they are equal), clamped to the point. A cell's entry is the parameter of
    // the border just crossed: the entry is never above either border parameter (they only
    // grow, and a step takes the smaller), so the larger of the crossed ones is the one
    // crossed last.
    if (n_col != 0) & (n_row != 0) {
        // The compiled loop steps along its first axis in fewer instructions than along its
        // second (it makes the first arm an inner loop, and the second arm's way back copies
        // registers), so the axis with more steps (the smaller delta) goes first: two copies
        // of the loop. Its arms are symmetric (a corner steps both ways), so which axis goes
        // first does not change what is visited.
        let mut f = Fast {
            index,
            t_entry,
            t: [t_max_col, t_max_row],
            n: [n_col, n_row],
        };
        if t_delta_col <= t_delta_row {
            let (delta, step) = ([t_delta_col, t_delta_row], [step_col_index, step_row_index]);
            fast_loop(&mut f, delta, step, &mut visit);
            ([t_max_col, t_max_row], [n_col, n_row]) = (f.t, f.n);
        } else {
            f.t.swap(0, 1);
            f.n.swap(0, 1);
            let (delta, step) = ([t_delta_row, t_delta_col], [step_row_index, step_col_index]);
            fast_loop(&mut f, delta, step, &mut visit);
            ([t_max_row, t_max_col], [n_row, n_col]) = (f.t, f.n);
        }
        (index, t_entry) = (f.index, f.t_entry);
    }
    // The steps taken, each at most the grid's size.
    col += step_col * (cols_left - n_col) as i64;
    row += step_row * (rows_left - n_row) as i64;
    if !(0..COLS as i64).contains(&col) || !(0..ROWS as i64).contains(&row) {
        return;
    }

    // The rest, to the end. The fast part stopped in the point's column or row (or left the
    // grid, above), and the walk never steps past either (which keeps rounding from
    // overshooting the point's cell and bounds it): from the point's row only column steps are
    // left, up to its column (its cell, not visited) or out of the grid; from its column only
    // row steps, whatever the border parameters' order (which then only gives the exit).
    if row == stop_row {
        for _ in 0..stop_col.abs_diff(col) {
            visit(index, t_entry, min(min(t_max_col, t_max_row), 1.0));
            index = index.wrapping_add_signed(step_col_index);
            t_entry = t_max_col;
            t_max_col += t_delta_col;
        }
    } else {
        debug_assert!(col == stop_col, "stopped in the row or column");
        for _ in 0..stop_row.abs_diff(row) {
            visit(index, t_entry, min(min(t_max_col, t_max_row), 1.0));
            index = index.wrapping_add_signed(step_row_index);
            t_entry = max(t_entry, t_max_row);
            t_max_row += t_delta_row;
        }
    }
}

/// `floor(x)` clamped to `-1..=len` (`x` finite), without libm's floor: for the clamped value,
/// a cast where it is not negative.
#[inline(always)]
fn floor_within(x: f64, len: usize) -> i32 {
    let c = x.clamp(-1.0, len as f64);
    if c < 0.0 {
        -1
    } else {
        c as i32
    }
}

/// The state of [`walk_from`]'s fast loop, along a first and a second axis (the columns and
/// the rows, or the rows and the columns): the cell, the last border's parameter, the next
/// borders' parameters and the steps left to the stops.
#[derive(Clone, Copy)]
struct Fast {
    index: usize,
    t_entry: f64,
    t: [f64; 2],
    n: [u64; 2],
}

/// [`walk_from`]'s fast loop (see there), `delta` and `step` along the axes of `f`.
#[inline(always)]
fn fast_loop(
    f: &mut Fast,
    [d0, d1]: [f64; 2],
    [s0, s1]: [isize; 2],
    visit: &mut impl FnMut(usize, f64, f64),
) {
    let Fast {
        mut index,
        mut t_entry,
        t: [mut t0, mut t1],
        n: [mut n0, mut n1],
    } = *f;
    // Only the loop's last step clamps its exit to the point (`min(t, 1.0)`); for every other
    // step the clamp changes nothing and is left out (one instruction of about fifteen per
    // cell; `docs/performance-log.md`, "Exact mode's walk without the clamp"). Why: an axis's
    // last step crosses its stop (the border into the point's column or row, or the grid's
    // edge where the point lies beyond it), at a distance m <= 501 cells from the sensor that
    // the point is at least as far as; every earlier step of that axis crosses a border at
    // least one cell before, whose exact parameter is at most (m - 1) / m <= 1 - 1/501. The
    // computed parameter is one division and at most 1001 additions of a rounded delta, each
    // rounding by less than 2^-53 of a value under 2: off by less than 1e-12, still below 1.
    // (A corner step is the last one when either axis's is.)
    loop {
        if t0 < t1 {
            n0 -= 1;
            if n0 == 0 {
                visit(index, t_entry, min(t0, 1.0));
                index = index.wrapping_add_signed(s0);
                t_entry = t0;
                t0 += d0;
                break;
            }
            visit(index, t_entry, t0);
            index = index.wrapping_add_signed(s0);
            t_entry = t0;
            t0 += d0;
        } else if t1 < t0 {
            n1 -= 1;
            if n1 == 0 {
                visit(index, t_entry, min(t1, 1.0));
                index = index.wrapping_add_signed(s1);
                t_entry = t1;
                t1 += d1;
                break;
            }
            visit(index, t_entry, t1);
            index = index.wrapping_add_signed(s1);
            t_entry = t1;
            t1 += d1;
        } else {
            // A corner: diagonally (the tie rule).
            n0 -= 1;
            n1 -= 1;
            let last = (n0 == 0) | (n1 == 0);
            visit(index, t_entry, if last { min(t0, 1.0) } else { t0 });
            index = index.wrapping_add_signed(s0).wrapping_add_signed(s1);
            t_entry = t0;
            t0 += d0;
            t1 += d1;
            if last {
                break;
            }
        }
    }
    *f = Fast {
        index,
        t_entry,
        t: [t0, t1],
        n: [n0, n1],
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{cell_of, CellIndex};

    fn cells(px: f32, py: f32) -> ([usize; 2048], usize) {
        let mut out = [0usize; 2048];
        let mut n = 0;
        trace(px, py, |i, t0, t1| {
            assert!(t0 <= t1, "t_entry {t0} > t_exit {t1}");
            out[n] = i;
            n += 1;
        });
        (out, n)
    }

    #[test]
    fn straight_ray_along_x() {
        // From the sensor cell (col 500) to a point in col 510: cells 500..=509 transmit.
        let (c, n) = cells(1.0, 0.0);
        assert_eq!(cell_of(1.0, 0.0), CellIndex::new(250, 510));
        assert_eq!(n, 10);
        for (k, &i) in c[..n].iter().enumerate() {
            assert_eq!(i, CellIndex::new(250, 500 + k).unwrap().linear());
        }
    }

    #[test]
    fn point_in_sensor_cell_transmits_nothing() {
        assert_eq!(cells(0.01, -0.02).1, 0);
        assert_eq!(cells(0.0, 0.0).1, 0);
    }

    #[test]
    fn outside_point_is_clipped_at_the_border() {
        // 1e6 m ahead: every column from the sensor's to the last one.
        let (_, n) = cells(1.0e6, 0.0);
        assert_eq!(n, COLS - 500);
        let (_, n) = cells(0.0, -1.0e6);
        assert_eq!(n, ROWS - 250);
        // And towards the first column and the first row.
        let (_, n) = cells(-1.0e6, 0.0);
        assert_eq!(n, 501);
        let (_, n) = cells(0.0, 1.0e6);
        assert_eq!(n, 251);
        // Slightly oblique, so that the ray never reaches its point's row or column and the
        // fast loop runs up to the border.
        for (x, y, want) in [
            (1.0e6, 1.0, COLS - 500),
            (-1.0e6, 1.0, 501),
            (1.0, -1.0e6, ROWS - 250),
            (1.0, 1.0e6, 251),
        ] {
            assert_eq!(cells(x, y).1, want, "ray to ({x}, {y})");
        }
    }

    #[test]
    fn only_the_last_exit_may_reach_the_point() {
        // What the fast loop's unclamped exits rest on (see `fast_loop`): before the last
        // cell a ray crosses, every exit is below 1, and the last one is at most 1. And, as
        // the step rule has it, no cell's entry is below the one before. Rays to points on
        // cell borders (as near as f32 gets) and a few ulps either side, in every direction,
        // near and far, some beyond the grid's edge.
        let mut rays = 0usize;
        for k in 0..4000u32 {
            let a = k as f32 * 0.7713 + 0.001;
            let r = [0.37f32, 3.0, 11.3, 24.9, 49.9, 60.0][k as usize % 6];
            let (x0, y0) = (r * libm::cosf(a), r * libm::sinf(a));
            // The border nearest to the point along x, or along y.
            let x_border = libm::roundf((x0 + 50.05) / 0.1) * 0.1 - 50.05;
            let y_border = 25.05 - libm::roundf((25.05 - y0) / 0.1) * 0.1;
            for d in -2i32..=2 {
                let nudge = |v: f32| f32::from_bits(v.to_bits().wrapping_add_signed(d));
                for (x, y) in [(nudge(x_border), y0), (x0, nudge(y_border))] {
                    let mut exits = [0.0f64; 2048];
                    let mut n = 0;
                    let mut entry = 0.0f64;
                    trace(x, y, |_, t0, t1| {
                        assert!(t0 <= t1, "entry {t0} after exit {t1} ({x}, {y})");
                        assert!(t0 >= entry, "entry {t0} below the one before ({x}, {y})");
                        entry = t0;
                        exits[n] = t1;
                        n += 1;
                    });
                    let Some((last, before)) = exits[..n].split_last() else {
                        continue;
                    };
                    assert!(*last <= 1.0, "last exit {last} past the point ({x}, {y})");
                    let below = before.iter().all(|&t| t < 1.0);
                    assert!(below, "an exit before the last at 1 ({x}, {y})");
                    rays += 1;
                }
            }
        }
        assert!(rays > 39_000, "{rays} rays crossed a cell");
    }

    #[test]
    fn oblique_ray_is_four_connected() {
        let (c, n) = cells(0.93, 0.87);
        let end = cell_of(0.93, 0.87).unwrap();
        assert_eq!(end, CellIndex::new(241, 509).unwrap());
        // No corner is hit, so every step changes one index: 9 + 9 cells.
        assert_eq!(n, 18);
        for w in c[..n].windows(2) {
            let (a, b) = (
                CellIndex::from_linear(w[0]).unwrap(),
                CellIndex::from_linear(w[1]).unwrap(),
            );
            assert_eq!(a.row.abs_diff(b.row) + a.col.abs_diff(b.col), 1);
        }
        let last = CellIndex::from_linear(c[n - 1]).unwrap();
        assert_eq!(last.row.abs_diff(end.row) + last.col.abs_diff(end.col), 1);
    }
}
