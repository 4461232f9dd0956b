//! Strided point input: reads x, y, z and intensity in place from any packed point record
//! (a KITTI `.bin` buffer, a `pcl::PointXYZI` array, a `sensor_msgs/PointCloud2` data block).

use crate::Error;

/// Where the four `f32` fields of one point record lie, in bytes from the record's start.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PointLayout {
    /// Bytes from one record to the next.
    pub stride: usize,
    /// Byte offset of x \[m\].
    pub x: usize,
    /// Byte offset of y \[m\].
    pub y: usize,
    /// Byte offset of z \[m\].
    pub z: usize,
    /// Byte offset of the intensity (remission).
    pub intensity: usize,
}

impl PointLayout {
    /// KITTI / SemanticKITTI `.bin`: four packed `f32` x, y, z, remission (16 bytes).
    pub const KITTI: Self = Self {
        stride: 16,
        x: 0,
        y: 4,
        z: 8,
        intensity: 12,
    };
    /// `pcl::PointXYZI`: x, y, z, padding, intensity, padding (32 bytes, intensity at 16).
    pub const PCL_XYZI: Self = Self {
        stride: 32,
        x: 0,
        y: 4,
        z: 8,
        intensity: 16,
    };

    /// Checks that every field fits inside one record.
    pub fn check(&self) -> Result<(), Error> {
        if self.stride < 4 {
            return Err(Error::StrideTooSmall);
        }
        for off in [self.x, self.y, self.z, self.intensity] {
            match off.checked_add(4) {
                Some(end) if end <= self.stride => {}
                _ => return Err(Error::FieldOutsideStride),
            }
        }
        Ok(())
    }

    /// One past the last byte any field of a record uses.
    fn used_bytes(&self) -> usize {
        // `check` guarantees each offset + 4 <= stride, so no overflow here.
        [self.x, self.y, self.z, self.intensity]
            .into_iter()
            .fold(0, |m, o| m.max(o + 4))
    }
}

/// One point as read from a record, in the sensor frame.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Point {
    /// Forward \[m\].
    pub x: f32,
    /// Left \[m\].
    pub y: f32,
    /// Up \[m\].
    pub z: f32,
    /// Remission, sensor units (KITTI: 0 to 1).
    pub intensity: f32,
}

impl Point {
    /// Returns true when all four fields are finite: the one rule for which points count. The
    /// layers ([`crate::GridMapper`]) and label encoding ([`crate::ClassCounts`]) both skip
    /// every other point.
    #[inline(always)]
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite() && self.intensity.is_finite()
    }
}

/// A checked, borrowed view of `count` point records in a byte buffer, read in native byte
/// order (KITTI files are little-endian, as are x86-64 and ARM hosts).
///
/// Once [`StridedPoints::new`] succeeds, reading any point is in bounds.
#[derive(Clone, Copy, Debug)]
pub struct StridedPoints<'a> {
    data: &'a [u8],
    count: usize,
    layout: PointLayout,
}

impl<'a> StridedPoints<'a> {
    /// Wraps `count` records of `layout` at the start of `data`. Fails when the layout is
    /// inconsistent or `data` is too short for `count` records (the last record only needs the
    /// bytes its fields use, so a trailing padding may be missing).
    pub fn new(data: &'a [u8], count: usize, layout: PointLayout) -> Result<Self, Error> {
        layout.check()?;
        if count > 0 {
            let need = (count - 1)
                .checked_mul(layout.stride)
                .and_then(|n| n.checked_add(layout.used_bytes()))
                .ok_or(Error::BufferTooShort)?;
            if data.len() < need {
                return Err(Error::BufferTooShort);
            }
        }
        Ok(Self {
            data,
            count,
            layout,
        })
    }

    /// Wraps a whole KITTI `.bin` buffer; fails when its length is not a multiple of 16 bytes.
    pub fn from_kitti_bytes(data: &'a [u8]) -> Result<Self, Error> {
        if !data.len().is_multiple_of(PointLayout::KITTI.stride) {
            return Err(Error::PartialPoint);
        }
        Self::new(
            data,
            data.len() / PointLayout::KITTI.stride,
            PointLayout::KITTI,
        )
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Returns true when there is no point.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The record layout.
    pub fn layout(&self) -> PointLayout {
        self.layout
    }

    /// Returns point `i`, or `None` when `i >= len()`.
    pub fn get(&self, i: usize) -> Option<Point> {
        if i >= self.count {
            return None;
        }
        let start = i * self.layout.stride;
        let rec = self.data.get(start..)?;
        Some(read_point(rec, &self.layout))
    }

    /// The points `start..end` as a view of their own (clamped to `0..len()`).
    pub fn range(&self, start: usize, end: usize) -> StridedPoints<'a> {
        let end = end.min(self.count);
        let start = start.min(end);
        let data = self
            .data
            .get(start.saturating_mul(self.layout.stride)..)
            .unwrap_or(&[]);
        Self {
            data,
            count: end - start,
            layout: self.layout,
        }
    }

    /// Every `step`-th point from `start` (`start`, `start + step`, ...) as a view of its own;
    /// empty when `step` is 0 or `start >= len()`.
    pub fn every(&self, start: usize, step: usize) -> StridedPoints<'a> {
        let empty = Self {
            data: &[],
            count: 0,
            layout: self.layout,
        };
        let Some(stride) = self.layout.stride.checked_mul(step) else {
            return empty;
        };
        if step == 0 || start >= self.count {
            return empty;
        }
        let Some(data) = self.data.get(start * self.layout.stride..) else {
            return empty;
        };
        Self {
            data,
            count: (self.count - start).div_ceil(step),
            layout: PointLayout {
                stride,
                ..self.layout
            },
        }
    }

    /// Iterates over the points in order.
    pub fn iter(&self) -> impl Iterator<Item = Point> + 'a {
        let layout = self.layout;
        let data = self.data;
        (0..self.count).map(move |i| {
            let rec = data.get(i * layout.stride..).unwrap_or(&[]);
            read_point(rec, &layout)
        })
    }
}

/// Points per [`PointChunk`].
pub(crate) const CHUNK: usize = 64;

/// Up to [`CHUNK`] points copied out of a [`StridedPoints`], one array per field: the loops
/// that then compute every point's cell or bin have no reads of strided bytes and no writes but
/// their own, so the compiler vectorises them, and the long arithmetic of one point overlaps
/// that of the next instead of waiting behind the previous point's read-modify-write of a
/// plane (consecutive points of a ring often share a cell or bin).
pub(crate) struct PointChunk {
    pub(crate) x: [f32; CHUNK],
    pub(crate) y: [f32; CHUNK],
    pub(crate) z: [f32; CHUNK],
    pub(crate) intensity: [f32; CHUNK],
    /// Number of points held.
    pub(crate) len: usize,
}

impl PointChunk {
    pub(crate) fn new() -> Self {
        Self {
            x: [0.0; CHUNK],
            y: [0.0; CHUNK],
            z: [0.0; CHUNK],
            intensity: [0.0; CHUNK],
            len: 0,
        }
    }

    /// Calls `f(chunk, index of its first point)` with the points of `points` in order,
    /// [`CHUNK`] at a time (the last chunk may hold fewer).
    #[inline(always)]
    pub(crate) fn for_each(&mut self, points: &StridedPoints<'_>, mut f: impl FnMut(&Self, usize)) {
        let mut start = 0;
        while start < points.len() {
            self.len = self.fill(points, start);
            if self.len == 0 {
                break;
            }
            f(self, start);
            start += self.len;
        }
    }

    /// Copies the fields of up to [`CHUNK`] points from point `start` on; returns how many.
    #[inline(always)]
    fn fill(&mut self, points: &StridedPoints<'_>, start: usize) -> usize {
        let l = points.layout;
        let n = points.count.saturating_sub(start).min(CHUNK);
        let fields = self
            .x
            .iter_mut()
            .zip(self.y.iter_mut())
            .zip(self.z.iter_mut().zip(self.intensity.iter_mut()));
        if l == PointLayout::KITTI {
            // KITTI's records (a .bin file, the common case) as fixed-size arrays: no length
            // check per field.
            let bytes = points
                .data
                .get(start.saturating_mul(16)..(start + n).saturating_mul(16))
                .unwrap_or(&[]);
            let (records, _) = bytes.as_chunks::<16>();
            let at =
                |r: &[u8; 16], o: usize| f32::from_ne_bytes([r[o], r[o + 1], r[o + 2], r[o + 3]]);
            for (((x, y), (z, i)), r) in fields.zip(records) {
                [*x, *y, *z, *i] = [at(r, 0), at(r, 4), at(r, 8), at(r, 12)];
            }
            return records.len();
        }
        // Record by record (`chunks`, not `chunks_exact`: the last record may end after its last
        // field); `stride >= 4` after `check`, `max` only keeps `chunks` from panicking.
        let bytes = points
            .data
            .get(start.saturating_mul(l.stride)..)
            .unwrap_or(&[]);
        let records = bytes.chunks(l.stride.max(1)).take(n);
        let mut copied = 0;
        for (((x, y), (z, i)), rec) in fields.zip(records) {
            let at = |off| read_f32(rec, off);
            [*x, *y, *z, *i] = [at(l.x), at(l.y), at(l.z), at(l.intensity)];
            copied += 1;
        }
        copied
    }

    /// Whether point `k` is finite (see [`Point::is_finite`]), for every `k` below [`CHUNK`].
    #[inline(always)]
    pub(crate) fn finite(&self, k: usize) -> bool {
        // `&` rather than `&&`: no branch in the vectorised loops.
        let f = |a: &[f32; CHUNK]| a.get(k).is_some_and(|v| v.is_finite());
        f(&self.x) & f(&self.y) & f(&self.z) & f(&self.intensity)
    }
}

#[inline(always)]
fn read_f32(rec: &[u8], off: usize) -> f32 {
    match rec.get(off..off + 4) {
        Some(&[a, b, c, d]) => f32::from_ne_bytes([a, b, c, d]),
        // Unreachable after `StridedPoints::new`; NaN makes the point skipped, never a panic.
        _ => f32::NAN,
    }
}

#[inline(always)]
fn read_point(rec: &[u8], l: &PointLayout) -> Point {
    Point {
        x: read_f32(rec, l.x),
        y: read_f32(rec, l.y),
        z: read_f32(rec, l.z),
        intensity: read_f32(rec, l.intensity),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_checks() {
        assert!(PointLayout::KITTI.check().is_ok());
        assert!(PointLayout::PCL_XYZI.check().is_ok());
        let mut l = PointLayout::KITTI;
        l.stride = 12;
        assert_eq!(l.check(), Err(Error::FieldOutsideStride));
        l.stride = 0;
        assert_eq!(l.check(), Err(Error::StrideTooSmall));
        l = PointLayout::KITTI;
        l.x = usize::MAX;
        assert_eq!(l.check(), Err(Error::FieldOutsideStride));
    }

    #[test]
    fn reads_records_in_place() {
        let mut buf = [0u8; 32];
        for (i, v) in [1.0f32, 2.0, 3.0, 0.5, 4.0, 5.0, 6.0, 0.25]
            .iter()
            .enumerate()
        {
            buf[i * 4..i * 4 + 4].copy_from_slice(&v.to_ne_bytes());
        }
        let p = StridedPoints::from_kitti_bytes(&buf).unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!(p.get(1).unwrap().z, 6.0);
        assert_eq!(p.iter().map(|q| q.intensity).sum::<f32>(), 0.75);
        assert!(p.get(2).is_none());
        assert_eq!(
            StridedPoints::from_kitti_bytes(&buf[..31]).unwrap_err(),
            Error::PartialPoint
        );
        assert_eq!(
            StridedPoints::new(&buf, 3, PointLayout::KITTI).unwrap_err(),
            Error::BufferTooShort
        );
        // The last record may lack trailing padding.
        let pcl = PointLayout::PCL_XYZI;
        assert!(StridedPoints::new(&buf[..20], 1, pcl).is_ok());
        assert!(StridedPoints::new(&buf[..19], 1, pcl).is_err());
        assert!(StridedPoints::new(&[], 0, pcl).unwrap().is_empty());
    }
}
