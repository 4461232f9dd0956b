//! Grid geometry: the one place where the grid's size, cell size and axes are written down.
//!
//! ```text
//!            col 0                    col 500                 col 1000
//!   row 0    +y = +25.05 m edge (vehicle's far left)
//!            .                           ^ y (left)
//!   row 250  .                 sensor    +----> x (forward, driving direction)
//!            .
//!   row 500  -y = -25.05 m edge (vehicle's far right)
//!            x = -50.05 m              x = 0                   x = +50.05 m
//! ```
//!
//! Storage is row-major: `index = row * COLS + col`. A `grid_map` / Eigen user who wants a
//! column-major matrix indexed `(col, row)` maps the same memory as the transpose.

/// Number of rows of the grid (the y axis, row 0 at +y).
pub const ROWS: usize = 501;
/// Number of columns of the grid (the x axis, column 0 at -x).
pub const COLS: usize = 1001;
/// Number of cells of one layer, `ROWS * COLS`.
pub const CELLS: usize = ROWS * COLS;
/// Edge length of a square cell \[m\].
pub const CELL_SIZE_M: f64 = 0.1;
/// x of the left edge of column 0 \[m\]; the grid covers `x` in `[-50.05, 50.05)`.
pub const X_MIN_M: f64 = -50.05;
/// y of the top edge of row 0 \[m\]; the grid covers `y` in `(-25.05, 25.05]`.
pub const Y_MAX_M: f64 = 25.05;
/// The cell that holds the sensor origin.
pub const SENSOR_CELL: CellIndex = CellIndex { row: 250, col: 500 };

/// Index of one cell: `row` in `0..ROWS`, `col` in `0..COLS`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CellIndex {
    /// Row, growing with -y (row 0 is the strip farthest to the vehicle's left).
    pub row: usize,
    /// Column, growing with x.
    pub col: usize,
}

impl CellIndex {
    /// Returns the cell at `row`, `col`, or `None` when it lies outside the grid.
    pub const fn new(row: usize, col: usize) -> Option<Self> {
        if row < ROWS && col < COLS {
            Some(Self { row, col })
        } else {
            None
        }
    }

    /// Returns the row-major storage index `row * COLS + col` (saturating at `usize::MAX` for a
    /// hand-made index far outside the grid, which then matches no cell).
    pub const fn linear(self) -> usize {
        self.row.saturating_mul(COLS).saturating_add(self.col)
    }

    /// Returns the cell stored at row-major `index`, or `None` when `index >= CELLS`.
    pub const fn from_linear(index: usize) -> Option<Self> {
        if index < CELLS {
            Some(Self {
                row: index / COLS,
                col: index % COLS,
            })
        } else {
            None
        }
    }

    /// Returns the metric position of the cell's centre.
    pub fn center(self) -> Position {
        Position {
            x: X_MIN_M + (self.col as f64 + 0.5) * CELL_SIZE_M,
            y: Y_MAX_M - (self.row as f64 + 0.5) * CELL_SIZE_M,
        }
    }
}

/// A metric position in the sensor frame (x forward, y left) \[m\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Position {
    /// Forward coordinate \[m\].
    pub x: f64,
    /// Leftward coordinate \[m\].
    pub y: f64,
}

impl Position {
    /// Returns the cell holding this position, or `None` outside the grid (or for NaN).
    pub fn cell(self) -> Option<CellIndex> {
        let (u, v) = grid_coords(self.x, self.y);
        cell_of_grid_coords(u, v)
    }
}

/// Continuous grid coordinates of a point: `u = (x + 50.05) / 0.1` (column axis) and
/// `v = (25.05 - y) / 0.1` (row axis), in f64. The cell is `(floor(v), floor(u))`.
///
/// Written as a division on purpose: a multiplication by 10 rounds differently at cell borders.
#[inline(always)]
pub fn grid_coords(x: f64, y: f64) -> (f64, f64) {
    ((x - X_MIN_M) / CELL_SIZE_M, (Y_MAX_M - y) / CELL_SIZE_M)
}

/// Returns the cell at grid coordinates `(u, v)` or `None` outside the grid.
#[inline(always)]
pub(crate) fn cell_of_grid_coords(u: f64, v: f64) -> Option<CellIndex> {
    // Comparisons reject NaN; truncation equals floor for the non-negative values left.
    if u >= 0.0 && u < COLS as f64 && v >= 0.0 && v < ROWS as f64 {
        Some(CellIndex {
            row: v as usize,
            col: u as usize,
        })
    } else {
        None
    }
}

/// Returns the cell holding the point `(x, y)` given in f32 sensor coordinates \[m\], or `None`
/// when it lies outside the grid or a coordinate is not finite.
#[inline(always)]
pub fn cell_of(x: f32, y: f32) -> Option<CellIndex> {
    let (u, v) = grid_coords(f64::from(x), f64::from(y));
    cell_of_grid_coords(u, v)
}

/// Row-major index (`row * COLS + col`, below [`CELLS`]) of the cell of every point
/// `(x[k], y[k])` into `cell[k]`, or `u32::MAX` for a point outside the grid or not finite:
/// [`cell_of`] for a chunk of points, without a branch per point, which vectorises.
#[inline(always)]
pub(crate) fn cells_of<const N: usize>(x: &[f32; N], y: &[f32; N], cell: &mut [u32; N]) {
    for ((cell, &x), &y) in cell.iter_mut().zip(x).zip(y) {
        let (u, v) = grid_coords(f64::from(x), f64::from(y));
        // Comparisons reject NaN. `floor_f64` of the clamped coordinates is their cast.
        let within = (u >= 0.0) & (u < COLS as f64) & (v >= 0.0) & (v < ROWS as f64);
        let col = floor_f64(u.clamp(0.0, COLS as f64)) as u32;
        let row = floor_f64(v.clamp(0.0, ROWS as f64)) as u32;
        let at = row.wrapping_mul(COLS as u32).wrapping_add(col);
        *cell = if within { at } else { u32::MAX };
    }
}

/// `floor(x)` (= `x as u32`) for `0 <= x < 2^23`, from float arithmetic and a bit cast only:
/// `x + 2^23` rounds to the nearest integer `n` (plus 2^23, whose bits then hold `n` in the low
/// bits), one less where that rounded up. Unlike `as`, which saturates and needs a scalar branch
/// on NaN, it vectorises. Callers clamp `x` into the range first.
#[inline(always)]
pub(crate) fn floor_f32(x: f32) -> u32 {
    const MAGIC: f32 = 8_388_608.0;
    let r = x + MAGIC;
    let n = r.to_bits().wrapping_sub(MAGIC.to_bits());
    n.wrapping_sub(u32::from(r - MAGIC > x))
}

/// `floor(x)` for `0 <= x < 2^52`, as [`floor_f32`] for f64 (`x + 2^52`); callers clamp `x`.
#[inline(always)]
pub(crate) fn floor_f64(x: f64) -> u64 {
    const MAGIC: f64 = 4_503_599_627_370_496.0;
    let r = x + MAGIC;
    let n = r.to_bits().wrapping_sub(MAGIC.to_bits());
    n.wrapping_sub(u64::from(r - MAGIC > x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_branch_free_floors_equal_the_casts() {
        // Every integer below 2^17 (the azimuth and range bins) with its neighbours and halves,
        // a sweep of bit patterns up to 2^23; f64 near every half cell and across the range.
        for n in 0..131_072u32 {
            let x = n as f32;
            for y in [
                x,
                x + 0.5,
                f32::from_bits(x.to_bits() + 1),
                f32::from_bits(x.to_bits().saturating_sub(1)),
            ] {
                assert_eq!(floor_f32(y), y as u32, "floor_f32({y:e})");
            }
        }
        let mut bits = 0u32;
        while f32::from_bits(bits) < 8_388_608.0 {
            let x = f32::from_bits(bits);
            assert_eq!(floor_f32(x), x as u32, "floor_f32({x:e})");
            bits += 997;
        }
        for k in 0..=2002u32 {
            for d in [-1e-12f64, -1e-15, 0.0, 1e-15, 1e-12, 0.25, 0.5, 0.75] {
                let x = (f64::from(k) * 0.5 + d).max(0.0);
                assert_eq!(floor_f64(x), x as u64, "floor_f64({x:e})");
                let y = f64::from_bits(x.to_bits().wrapping_sub(1)).max(0.0);
                assert_eq!(floor_f64(y), y as u64, "floor_f64({y:e})");
            }
        }
        let mut x = 1e-300f64;
        while x < 4.0e15 {
            assert_eq!(floor_f64(x), x as u64, "floor_f64({x:e})");
            x *= 1.0001;
        }
    }

    #[test]
    fn sensor_origin_is_in_the_sensor_cell() {
        assert_eq!(cell_of(0.0, 0.0), Some(SENSOR_CELL));
    }

    #[test]
    fn corners_of_the_grid() {
        assert_eq!(cell_of(-50.05, 25.05), CellIndex::new(0, 0));
        assert_eq!(cell_of(50.04, -25.04), CellIndex::new(500, 1000));
        assert_eq!(cell_of(50.06, 0.0), None);
        assert_eq!(cell_of(0.0, -25.06), None);
        assert_eq!(cell_of(f32::NAN, 0.0), None);
        assert_eq!(cell_of(-1e30, 0.0), None);
    }

    #[test]
    fn linear_round_trip() {
        let c = CellIndex::new(17, 999).unwrap();
        assert_eq!(CellIndex::from_linear(c.linear()), Some(c));
        assert_eq!(CellIndex::from_linear(CELLS), None);
        assert_eq!(CellIndex::new(501, 0), None);
        assert_eq!(c.center().cell(), Some(c));
    }
}
