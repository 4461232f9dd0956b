//! Cell encoding of labelled points: per-cell class counts, and the weighted argmax that turns
//! them into one class per cell (the sparse ground truth of a scan, or, aggregated over many
//! scans, the dense ground truth).
//!
//! A cell's class is `argmax_k w_k * n[cell][k]` with the weights of [`CLASS_WEIGHTS`], ties going
//! to the lower class id; a cell with no labelled point is [`UNLABELED`].

use crate::geometry::{cells_of, CELLS};
use crate::labels::{LabelMap, CLASSES, CLASS_WEIGHTS, RAW_LABELS, UNLABELED};
use crate::points::{PointChunk, StridedPoints, CHUNK};
use crate::Error;
use nalgebra::Isometry3;

/// Length in `u16` elements of a [`ClassCounts`] buffer: `CELLS * CLASSES` (12.0 MB).
pub const CLASS_COUNTS_LEN: usize = CELLS * CLASSES;

/// Which labelled points to count.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Select {
    /// Every labelled point.
    All,
    /// Points that are neither moving (raw 252-259) nor unlabeled: what dense ground truth
    /// aggregates over scans.
    Static,
    /// Moving points only (raw 252-259): what dense ground truth takes from the current scan.
    Moving,
}

/// What [`ClassCounts::add_points`] counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CountStats {
    /// Points selected and counted in a grid cell.
    pub counted: usize,
    /// Selected points that fell outside the grid after the transform.
    pub outside_grid: usize,
    /// Points skipped: a coordinate or the intensity not finite (as the layers skip them),
    /// unlabeled, or not selected.
    pub skipped: usize,
}

/// Per-cell, per-class point counts in caller-provided storage of [`CLASS_COUNTS_LEN`] `u16`
/// (saturating at 65535 per class and cell).
///
/// The storage holds one plane of [`CELLS`] counts per class, class 0 first: neighbouring
/// points mostly have the same class, so their counts share cache lines.
#[derive(Debug)]
pub struct ClassCounts<B> {
    buf: B,
}

impl<B: AsRef<[u16]> + AsMut<[u16]>> ClassCounts<B> {
    /// Takes the storage and clears it; fails when it holds fewer than [`CLASS_COUNTS_LEN`]
    /// values.
    pub fn new(mut buf: B) -> Result<Self, Error> {
        buf.as_mut()
            .get_mut(..CLASS_COUNTS_LEN)
            .ok_or(Error::BufferTooShort)?
            .fill(0);
        Ok(Self { buf })
    }

    /// Sets every count to zero.
    pub fn clear(&mut self) {
        self.counts_mut().fill(0);
    }

    /// Sets the counts of the given cells to zero (indices outside the grid are ignored): cheaper
    /// than [`ClassCounts::clear`] when few cells were counted.
    pub fn clear_cells(&mut self, cells: impl IntoIterator<Item = usize>) {
        let counts = self.counts_mut();
        for cell in cells.into_iter().filter(|&cell| cell < CELLS) {
            for plane in counts.chunks_exact_mut(CELLS) {
                if let Some(n) = plane.get_mut(cell) {
                    *n = 0;
                }
            }
        }
    }

    /// Gives back the storage.
    pub fn into_inner(self) -> B {
        self.buf
    }

    fn counts(&self) -> &[u16] {
        self.buf.as_ref().get(..CLASS_COUNTS_LEN).unwrap_or(&[])
    }

    fn counts_mut(&mut self) -> &mut [u16] {
        self.buf
            .as_mut()
            .get_mut(..CLASS_COUNTS_LEN)
            .unwrap_or(&mut [])
    }

    /// The 12 counts of cell `index` (all zero for an index outside the grid).
    pub fn cell(&self, index: usize) -> [u16; CLASSES] {
        let mut out = [0; CLASSES];
        if index < CELLS {
            for (o, plane) in out.iter_mut().zip(self.counts().chunks_exact(CELLS)) {
                *o = plane.get(index).copied().unwrap_or(0);
            }
        }
        out
    }

    /// Counts the `select`ed points of one scan, `labels[i]` being point `i`'s SemanticKITTI
    /// label word, each point moved by `transform` (into the frame of the grid) while it is
    /// read: no point is copied. Fails with [`Error::LengthMismatch`] when there are not as many
    /// labels as points.
    pub fn add_points(
        &mut self,
        points: &StridedPoints<'_>,
        labels: &[u32],
        map: &LabelMap,
        transform: Option<&Isometry3<f32>>,
        select: Select,
    ) -> Result<CountStats, Error> {
        if labels.len() != points.len() {
            return Err(Error::LengthMismatch);
        }
        let mut stats = CountStats::default();
        // Only x and y of a moved point matter: the top two rows of the rigid transform, taken
        // from the isometry once rather than rotating each point by its quaternion. Without a
        // transform, the identity's rows give every finite point its own x and y (at most a
        // -0.0 turns +0.0, which lies in the same cell).
        let [a, b] = transform.map_or([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]], |t| {
            let m = t.to_homogeneous();
            [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(0, 3)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)], m[(1, 3)]],
            ]
        });
        let counts = self.counts_mut();
        // By chunks, in two passes (see `PointChunk`): every point's cell, then the increments.
        let mut cell = [0u32; CHUNK];
        let (mut x, mut y) = ([0f32; CHUNK], [0f32; CHUNK]);
        let (mut class, mut counter) = ([0u32; CHUNK], [0u32; CHUNK]);
        let (want_static, want_moving) = match select {
            Select::All => (true, true),
            Select::Static => (true, false),
            Select::Moving => (false, true),
        };
        // Per raw label, its class if `select` takes it, else UNLABELED; the last entry for
        // every raw label the map does not cover.
        let mut wanted = [UNLABELED; RAW_LABELS + 1];
        for (raw, w) in wanted.iter_mut().enumerate().take(RAW_LABELS) {
            let label = raw as u32;
            let selected = if LabelMap::is_moving(label) {
                want_moving
            } else {
                want_static
            };
            if selected {
                *w = map.class_of(label);
            }
        }
        const OUTSIDE: u32 = u32::MAX - 1;
        const NOT_FINITE: u32 = u32::MAX;
        PointChunk::new().for_each(points, |c, start| {
            // The cells, in loops simple enough to vectorise: the moved points, their cells,
            // then `OUTSIDE` for a point outside the grid and `NOT_FINITE` for a point that is
            // not finite (the layers' rule, `Point::is_finite`, so that no cell gets a label
            // that every layer shows as empty).
            for (k, (x, y)) in x.iter_mut().zip(y.iter_mut()).enumerate() {
                let (px, py, pz) = (c.x[k], c.y[k], c.z[k]);
                *x = a[0] * px + a[1] * py + a[2] * pz + a[3];
                *y = b[0] * px + b[1] * py + b[2] * pz + b[3];
            }
            cells_of(&x, &y, &mut cell);
            for (k, cell) in cell.iter_mut().enumerate() {
                let outside = if *cell == u32::MAX { OUTSIDE } else { *cell };
                *cell = if c.finite(k) { outside } else { NOT_FINITE };
            }
            // Then each point's class (a table lookup, scalar), its counter (u32::MAX when not
            // counted) in a loop that vectorises, and the increments.
            let labels = labels.get(start..).unwrap_or(&[]);
            for (class, &label) in class.iter_mut().zip(labels) {
                *class = u32::from(wanted[((label & 0xffff) as usize).min(RAW_LABELS)]);
            }
            // (Sums in u32 and tests for equality only: in the baseline x86-64 build, wider
            // sums and unsigned comparisons cost several instructions per lane.)
            let (mut wanted_n, mut counted) = (0u32, 0u32);
            let len = c.len as u32;
            let each = counter.iter_mut().zip(cell.iter().zip(class.iter()));
            for (k, (counter, (&cell, &class))) in (0u32..).zip(each) {
                let selected = (class != u32::from(UNLABELED)) & (cell != NOT_FINITE) & (k < len);
                let ok = selected & (cell != OUTSIDE);
                // Below CLASS_COUNTS_LEN when counted.
                let at = class.wrapping_mul(CELLS as u32).wrapping_add(cell);
                *counter = if ok { at } else { u32::MAX };
                wanted_n += u32::from(selected);
                counted += u32::from(ok);
            }
            let (wanted_n, counted) = (wanted_n as usize, counted as usize);
            for &at in counter.iter().take(c.len) {
                if let Some(n) = counts.get_mut(at as usize) {
                    *n = n.saturating_add(1);
                }
            }
            stats.skipped += c.len - wanted_n;
            stats.counted += counted;
            stats.outside_grid += wanted_n - counted;
        });
        Ok(stats)
    }

    /// Writes every cell's class into `out` (`CELLS` values); returns the number of labelled
    /// cells.
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, Error> {
        let out = out.get_mut(..CELLS).ok_or(Error::BufferTooShort)?;
        let mut labelled = 0;
        self.encode_blocks(|start, classes| {
            let out = out.get_mut(start..).unwrap_or(&mut []);
            for (o, &class) in out.iter_mut().zip(classes) {
                *o = class;
                labelled += usize::from(class != UNLABELED);
            }
        });
        Ok(labelled)
    }

    /// Overwrites the cells of `out` that hold any counted point with their encoded class and
    /// leaves the others as they are (how dense ground truth superimposes the current scan's
    /// moving points); returns the number of cells overwritten.
    pub fn encode_over(&self, out: &mut [u8]) -> Result<usize, Error> {
        let out = out.get_mut(..CELLS).ok_or(Error::BufferTooShort)?;
        let mut n = 0;
        self.encode_blocks(|start, classes| {
            let out = out.get_mut(start..).unwrap_or(&mut []);
            for (o, &class) in out.iter_mut().zip(classes) {
                if class != UNLABELED {
                    *o = class;
                    n += 1;
                }
            }
        });
        Ok(n)
    }

    /// Calls `f(first cell, classes)` with every cell's [`encode_cell`] class, by blocks of
    /// cells in order (the last block may be shorter): the argmax runs over the class planes
    /// for a whole block at once, which vectorises.
    fn encode_blocks(&self, mut f: impl FnMut(usize, &[u8])) {
        const BLOCK: usize = 256;
        let mut best = [UNLABELED; BLOCK];
        let mut best_score = [0u32; BLOCK];
        let counts = self.counts();
        for start in (0..CELLS).step_by(BLOCK) {
            let len = BLOCK.min(CELLS - start);
            best.fill(UNLABELED);
            best_score.fill(0);
            let planes = counts.chunks_exact(CELLS).zip(CLASS_WEIGHTS.iter());
            for (k, (plane, &w)) in planes.enumerate() {
                let plane = plane.get(start..start + len).unwrap_or(&[]);
                let each = best.iter_mut().zip(best_score.iter_mut()).zip(plane);
                for ((best, best_score), &n) in each {
                    // Strictly greater: ties go to the lower class id, as in `encode_cell`.
                    let score = u32::from(n) * w;
                    let better = score > *best_score;
                    *best_score = if better { score } else { *best_score };
                    *best = if better { k as u8 } else { *best };
                }
            }
            f(start, best.get(..len).unwrap_or(&[]));
        }
    }
}

/// The weighted argmax of one cell's counts, ties to the lower class id, [`UNLABELED`] when all
/// counts are zero.
#[inline]
pub fn encode_cell(counts: &[u16]) -> u8 {
    let mut best = UNLABELED;
    let mut best_score = 0u32;
    for (k, (&n, &w)) in counts.iter().zip(CLASS_WEIGHTS.iter()).enumerate() {
        let score = u32::from(n) * w;
        if score > best_score {
            best_score = score;
            best = k as u8;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::COLS;

    #[test]
    fn weighted_argmax_with_ties_to_the_lower_id() {
        let mut c = [0u16; CLASSES];
        assert_eq!(encode_cell(&c), UNLABELED);
        c[4] = 5; // road: 5 * 1
        c[1] = 1; // person: 1 * 5, tie -> lower id
        assert_eq!(encode_cell(&c), 1);
        c[4] = 6;
        assert_eq!(encode_cell(&c), 4);
        c[0] = 2; // vehicle: 10
        assert_eq!(encode_cell(&c), 0);
    }

    #[test]
    fn cells_keep_their_own_counts_and_clear_alone() {
        extern crate std;
        use std::vec;
        // Cells at both ends of the grid and beside each other, each with points of two classes.
        let cells = [0usize, 1, COLS, CELLS - 1];
        let mut bytes = vec::Vec::new();
        let mut labels = vec::Vec::new();
        for (n, &cell) in cells.iter().enumerate() {
            let (row, col) = (cell / COLS, cell % COLS);
            let x = -50.0 + 0.1 * col as f32;
            let y = 25.0 - 0.1 * row as f32;
            // n + 1 points of road (raw 40, class 4), one of vegetation (raw 70, class 9).
            for raw in core::iter::repeat_n(40u32, n + 1).chain([70]) {
                for v in [x, y, -1.0, 0.5] {
                    bytes.extend_from_slice(&v.to_ne_bytes());
                }
                labels.push(raw);
            }
        }
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        let mut counts = ClassCounts::new(vec![0u16; CLASS_COUNTS_LEN]).unwrap();
        let map = LabelMap::default();
        counts
            .add_points(&points, &labels, &map, None, Select::All)
            .unwrap();
        let want = |n: usize| {
            let mut c = [0u16; CLASSES];
            c[4] = n as u16 + 1;
            c[9] = 1;
            c
        };
        for (n, &cell) in cells.iter().enumerate() {
            assert_eq!(counts.cell(cell), want(n), "cell {cell}");
        }
        assert_eq!(counts.cell(2), [0; CLASSES]);
        assert_eq!(counts.cell(CELLS), [0; CLASSES]);
        counts.clear_cells([1, CELLS - 1, CELLS, usize::MAX]);
        for (n, &cell) in cells.iter().enumerate() {
            let cleared = cell == 1 || cell == CELLS - 1;
            let expected = if cleared { [0; CLASSES] } else { want(n) };
            assert_eq!(counts.cell(cell), expected, "cell {cell} after clear_cells");
        }
        // The storage as documented: one plane of CELLS counts per class, class 0 first.
        let buf = counts.into_inner();
        assert_eq!(buf[4 * CELLS], 1, "road at cell 0");
        assert_eq!(buf[9 * CELLS], 1, "vegetation at cell 0");
        assert_eq!(buf[4 * CELLS + COLS], 3, "road at cell COLS");
        assert_eq!(
            buf.iter().map(|&n| usize::from(n)).sum::<usize>(),
            1 + 1 + 3 + 1
        );
    }
}
