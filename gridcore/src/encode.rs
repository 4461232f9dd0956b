//! Cell encoding of labelled points: per-cell class counts, and the weighted argmax that turns
//! them into one class per cell (the sparse ground truth of a scan, or, aggregated over many
//! scans, the dense ground truth).
//!
//! A cell's class is `argmax_k w_k * n[cell][k]` with the weights of [`CLASS_WEIGHTS`], ties going
//! to the lower class id; a cell with no labelled point is [`UNLABELED`].

use crate::geometry::{floor_f64, grid_coords, CELLS, COLS, ROWS};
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
        for cell in cells {
            let range = cell
                .checked_mul(CLASSES)
                .and_then(|start| counts.get_mut(start..start.checked_add(CLASSES)?));
            if let Some(c) = range {
                c.fill(0);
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
        let counts = index
            .checked_mul(CLASSES)
            .and_then(|start| self.counts().get(start..start.checked_add(CLASSES)?));
        if let Some(c) = counts {
            out.copy_from_slice(c);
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
        // By chunks, in two passes (see `PointChunk`): every point's counter, then the
        // increments.
        let mut counter = [0u32; CHUNK];
        let mut class = [0u32; CHUNK];
        let mut cell = [0u32; CHUNK];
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
        PointChunk::new().for_each(points, |c, start| {
            // Three loops, each simple enough to vectorise: the classes (UNLABELED for a point
            // not counted), the cells (u32::MAX outside the grid), then the counters.
            let labels = labels.get(start..).unwrap_or(&[]);
            for (k, (class, &label)) in class.iter_mut().zip(labels).enumerate() {
                let raw = ((label & 0xffff) as usize).min(RAW_LABELS);
                // The layers' rule for which points count (`Point::is_finite`), so that no cell
                // gets a label that every layer shows as empty.
                let ok = c.finite(k);
                *class = u32::from(if ok { wanted[raw] } else { UNLABELED });
            }
            for (k, cell) in cell.iter_mut().enumerate() {
                let (px, py, pz) = (c.x[k], c.y[k], c.z[k]);
                let x = a[0] * px + a[1] * py + a[2] * pz + a[3];
                let y = b[0] * px + b[1] * py + b[2] * pz + b[3];
                // `cell_of`, without a branch.
                let (u, v) = grid_coords(f64::from(x), f64::from(y));
                let within = (u >= 0.0) & (u < COLS as f64) & (v >= 0.0) & (v < ROWS as f64);
                // `floor_f64` of the clamped coordinates is their cast, and vectorises.
                let col = floor_f64(u.clamp(0.0, COLS as f64)) as u32;
                let row = floor_f64(v.clamp(0.0, ROWS as f64)) as u32;
                let at = row.wrapping_mul(COLS as u32).wrapping_add(col);
                *cell = if within { at } else { u32::MAX };
            }
            let (mut wanted, mut counted) = (0, 0);
            let each = counter.iter_mut().zip(class.iter().zip(cell.iter()));
            for (k, (counter, (&class, &cell))) in each.enumerate() {
                let ok = (class != u32::from(UNLABELED)) & (k < c.len);
                let within = cell != u32::MAX;
                // Below CLASS_COUNTS_LEN when counted; past every counter otherwise.
                let at = cell.wrapping_mul(CLASSES as u32).wrapping_add(class);
                *counter = if ok & within { at } else { u32::MAX };
                wanted += usize::from(ok);
                counted += usize::from(ok & within);
            }
            stats.skipped += c.len - wanted;
            stats.counted += counted;
            stats.outside_grid += wanted - counted;
            for &i in counter.iter().take(c.len) {
                if let Some(n) = counts.get_mut(i as usize) {
                    *n = n.saturating_add(1);
                }
            }
        });
        Ok(stats)
    }

    /// Writes every cell's class into `out` (`CELLS` values); returns the number of labelled
    /// cells.
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, Error> {
        let out = out.get_mut(..CELLS).ok_or(Error::BufferTooShort)?;
        let mut labelled = 0;
        for (o, c) in out.iter_mut().zip(self.counts().chunks_exact(CLASSES)) {
            *o = encode_cell(c);
            labelled += usize::from(*o != UNLABELED);
        }
        Ok(labelled)
    }

    /// Overwrites the cells of `out` that hold any counted point with their encoded class and
    /// leaves the others as they are (how dense ground truth superimposes the current scan's
    /// moving points); returns the number of cells overwritten.
    pub fn encode_over(&self, out: &mut [u8]) -> Result<usize, Error> {
        let out = out.get_mut(..CELLS).ok_or(Error::BufferTooShort)?;
        let mut n = 0;
        for (o, c) in out.iter_mut().zip(self.counts().chunks_exact(CLASSES)) {
            let class = encode_cell(c);
            if class != UNLABELED {
                *o = class;
                n += 1;
            }
        }
        Ok(n)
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
}
