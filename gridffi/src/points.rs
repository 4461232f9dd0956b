//! The caller's strided point records, checked into gridcore's `StridedPoints`.

use crate::gridcore_status;
use gridcore::{PointLayout, StridedPoints};

/// The caller's strided point buffer as a checked slice; `layout` is the ABI's
/// `[stride, x_offset, y_offset, z_offset, intensity_offset]`.
///
/// # Safety
/// `points` must point to `count` readable records of `stride` bytes (the last record needs
/// only the bytes its fields use).
pub(crate) unsafe fn strided<'a>(
    points: *const u8,
    count: usize,
    layout: [usize; 5],
) -> Result<StridedPoints<'a>, gridcore_status> {
    let [stride, x, y, z, intensity] = layout;
    let layout = PointLayout {
        stride,
        x,
        y,
        z,
        intensity,
    };
    layout.check().map_err(gridcore_status::from)?;
    if count == 0 {
        return StridedPoints::new(&[], 0, layout).map_err(gridcore_status::from);
    }
    if points.is_null() {
        return Err(gridcore_status::NullParameter);
    }
    let used = [layout.x, layout.y, layout.z, layout.intensity]
        .iter()
        .map(|o| o + 4)
        .max()
        .unwrap_or(0);
    let len = (count - 1)
        .checked_mul(layout.stride)
        .and_then(|n| n.checked_add(used))
        .filter(|&n| n <= isize::MAX as usize)
        .ok_or(gridcore_status::SizeOverflow)?;
    // SAFETY: the caller promises `len` readable bytes at `points` (see above).
    let data = unsafe { std::slice::from_raw_parts(points, len) };
    StridedPoints::new(data, count, layout).map_err(gridcore_status::from)
}
