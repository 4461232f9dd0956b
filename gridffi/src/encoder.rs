//! The label encoder handle: per-cell class counts reused call after call.

use crate::boundary::lock;
use crate::gridcore_status;
use crate::handles::Registry;
use crate::points::strided;
use gridcore::{ClassCounts, LabelMap, Select, CELLS};
use std::sync::Mutex;

/// Storage for label encoding (12 MB of per-cell class counts) reused call after call. Opaque
/// handle.
pub struct gridcore_encoder {
    _opaque: [u8; 0],
}

static ENCODERS: Registry<Mutex<EncoderState>> = Registry::new();

/// What an encoder handle stands for: class counts kept all zero between calls.
struct EncoderState {
    counts: ClassCounts<Box<[u16]>>,
    /// Set while a call may have left counts behind (a panic inside one): the next call then
    /// clears all 12 MB instead of the cells its points touched.
    dirty: bool,
}

/// Creates a label encoder: 12 MB of class counts, allocated here once and reused by every
/// `gridcore_encoder_encode` (which clears only the cells its scan touched). Free it with
/// `gridcore_encoder_free`.
///
/// # Safety
/// `out` must be writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_encoder_new(out: *mut *mut gridcore_encoder) -> gridcore_status {
    ffi_boundary!({
        non_null!(out);
        match ClassCounts::new_boxed() {
            Ok(counts) => {
                let state = EncoderState {
                    counts,
                    dirty: false,
                };
                // SAFETY: out checked non-null.
                unsafe { *out = ENCODERS.insert(Mutex::new(state)) };
                gridcore_status::Ok
            }
            Err(e) => e.into(),
        }
    })
}

/// Frees an encoder. NULL, freed and never-created handles are ignored.
#[no_mangle]
pub extern "C" fn gridcore_encoder_free(encoder: *mut gridcore_encoder) {
    let _ = std::panic::catch_unwind(|| drop(ENCODERS.remove(encoder)));
}

/// Encodes a labelled scan as its sparse semantic grid: `labels[i]` is point `i`'s
/// SemanticKITTI label word (semantic label in the lower 16 bits); `out` (`len` bytes, at least
/// `GRIDCORE_CELLS`) gets one class id per cell (0 vehicle ... 11 terrain, 255 unlabeled), by
/// the weighted majority of the cell's labelled points. `*out_labelled` gets the number of
/// labelled cells. Points are read as in `gridcore_mapper_compute`, and the points that count
/// are the same: a point with a NaN or infinite field labels no cell. Allocates nothing.
///
/// # Safety
/// `points` as in `gridcore_mapper_compute`; `labels` readable for `count` values; `out`
/// writable for `len` bytes; `out_labelled` writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_encoder_encode(
    encoder: *mut gridcore_encoder,
    points: *const u8,
    count: usize,
    stride: usize,
    x_offset: usize,
    y_offset: usize,
    z_offset: usize,
    intensity_offset: usize,
    labels: *const u32,
    out: *mut u8,
    len: usize,
    out_labelled: *mut usize,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(encoder, out, out_labelled);
        let object = live!(ENCODERS, encoder);
        if count > 0 && labels.is_null() {
            return gridcore_status::NullParameter;
        }
        if len < CELLS {
            return gridcore_status::BufferTooSmall;
        }
        let layout = [stride, x_offset, y_offset, z_offset, intensity_offset];
        // SAFETY: the caller's promise on `points`.
        let pts = match unsafe { strided(points, count, layout) } {
            Ok(p) => p,
            Err(s) => return s,
        };
        // A slice may span at most isize::MAX bytes: as for the points, a larger count is an
        // overflow, never a slice built over it.
        if count.checked_mul(4).is_none_or(|n| n > isize::MAX as usize) {
            return gridcore_status::SizeOverflow;
        }
        let labels: &[u32] = if count == 0 {
            &[]
        } else {
            // SAFETY: caller promises count readable u32 at labels (checked non-null, size
            // checked above).
            unsafe { std::slice::from_raw_parts(labels, count) }
        };
        // Only the grid is written, whatever `len` says beyond it.
        // SAFETY: out writable for len >= CELLS bytes.
        let out = unsafe { std::slice::from_raw_parts_mut(out, CELLS) };
        let mut state = lock(&object);
        if state.dirty {
            state.counts.clear();
        }
        state.dirty = true;
        let counts = &mut state.counts;
        let status = match counts
            .add_points(&pts, labels, &LabelMap::default(), None, Select::All)
            .and_then(|_| counts.encode(out))
        {
            Ok(n) => {
                // SAFETY: checked non-null.
                unsafe { *out_labelled = n };
                gridcore_status::Ok
            }
            Err(e) => e.into(),
        };
        // Back to all zero by clearing the cells this scan's points fell in (what add_points
        // counted), not the whole 12 MB.
        let touched = pts
            .iter()
            .filter(|p| p.is_finite())
            .filter_map(|p| gridcore::cell_of(p.x, p.y))
            .map(|c| c.linear());
        counts.clear_cells(touched);
        state.dirty = false;
        status
    })
}
