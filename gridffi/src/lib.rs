//! The C ABI of gridcore, for C and C++ perception code (PCL, ROS 1). Packaged as
//! `libgridcore.a` / `libgridcore.so` with the generated header `include/gridcore.h`.
//!
//! Conventions (after rustls-ffi): every symbol starts with `gridcore_`; a mapper is an opaque
//! handle made by [`gridcore_mapper_new`] and released by [`gridcore_mapper_free`] (which
//! accepts NULL); every function but `_free` and `_version` returns a [`gridcore_status`],
//! checks its pointers for NULL, and catches panics (`GRIDCORE_STATUS_PANIC`). Bulk data goes
//! through caller-owned buffers as pointer + length, with an `out_n` for what was written.
//!
//! Threads: one handle must not be used by two threads at once, nor freed while in use;
//! distinct handles are independent.
#![allow(non_camel_case_types)]

use gridcore::{
    ClassCounts, GridMapper, LabelMap, Layer, MapperConfig, PointLayout, PolarConfig, PolarGrid,
    PolarLut, Select, StridedPoints, CELLS, CLASS_COUNTS_LEN, LAYERS_LEN, SCRATCH_LEN,
};
use std::collections::HashSet;
use std::ffi::c_char;
use std::sync::{Mutex, OnceLock};

/// Major version of the library (kept equal to Cargo.toml by a test).
pub const GRIDCORE_VERSION_MAJOR: u32 = 0;
/// Minor version of the library.
pub const GRIDCORE_VERSION_MINOR: u32 = 1;
/// Patch version of the library.
pub const GRIDCORE_VERSION_PATCH: u32 = 0;
/// Rows of a grid (the y axis; row 0 at +y, the vehicle's far left).
pub const GRIDCORE_ROWS: usize = 501;
/// Columns of a grid (the x axis; column 0 at -x).
pub const GRIDCORE_COLS: usize = 1001;
/// Cells of one layer, `GRIDCORE_ROWS * GRIDCORE_COLS`; storage is row-major.
pub const GRIDCORE_CELLS: usize = 501 * 1001;
/// Number of layers: intensity, min detected height, max detected height, observability, min
/// observed height (in this order).
pub const GRIDCORE_LAYERS: u32 = 5;
/// Mode: exact ray casting (the reference).
pub const GRIDCORE_MODE_EXACT: u32 = 0;
/// Mode: polar accumulation remapped through a lookup table (faster, approximate dense layers).
pub const GRIDCORE_MODE_POLAR: u32 = 1;
/// Class id of an unlabeled cell.
pub const GRIDCORE_UNLABELED: u8 = 255;

/// Result of a call. Values are fixed and never renumbered.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum gridcore_status {
    /// Success.
    Ok = 0,
    /// A required pointer argument was NULL.
    NullParameter = 1,
    /// An argument is out of range: a mode or layer number, a stride smaller than the fields it
    /// must hold, a field offset outside the stride, a non-finite height offset.
    InvalidArgument = 2,
    /// An output buffer is shorter than what must be written.
    BufferTooSmall = 3,
    /// The handle was never created by this library or was already freed.
    InvalidHandle = 4,
    /// A bug inside the library: a Rust panic was caught at the boundary.
    Panic = 5,
    /// A size computation overflowed (count * stride beyond the address space).
    SizeOverflow = 6,
}

impl gridcore_status {
    fn message(self) -> &'static str {
        match self {
            gridcore_status::Ok => "ok",
            gridcore_status::NullParameter => "a required pointer argument was NULL",
            gridcore_status::InvalidArgument => "an argument is out of range",
            gridcore_status::BufferTooSmall => "an output buffer is too small",
            gridcore_status::InvalidHandle => "the handle was never created or was already freed",
            gridcore_status::Panic => "internal error: a panic was caught at the library boundary",
            gridcore_status::SizeOverflow => "a size computation overflowed",
        }
    }
}

impl From<gridcore::Error> for gridcore_status {
    fn from(e: gridcore::Error) -> Self {
        match e {
            gridcore::Error::BufferTooShort => gridcore_status::BufferTooSmall,
            _ => gridcore_status::InvalidArgument,
        }
    }
}

/// What one scan contributed.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct gridcore_stats {
    /// Points given.
    pub points: usize,
    /// Finite points inside the grid.
    pub used: usize,
    /// Points skipped because a field was NaN or infinite.
    pub skipped_non_finite: usize,
    /// Finite points outside the grid (their rays still count up to the grid border).
    pub outside_grid: usize,
}

/// The polar lookup table and polar grid of a polar-mode mapper.
type Polar = (PolarLut<Box<[u32]>>, PolarGrid<Box<[f32]>>);

/// A grid mapper: storage for one grid map (14 MB; 27 MB in polar mode) reused scan after
/// scan. Opaque.
pub struct gridcore_mapper {
    mapper: GridMapper<Box<[f32]>, Box<[u32]>>,
    polar: Option<Polar>,
    last: gridcore_stats,
}

/// Runs `body`, turning a panic into `GRIDCORE_STATUS_PANIC`: the one panic boundary of every
/// exported function.
macro_rules! ffi_boundary {
    ($body:block) => {
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| -> gridcore_status {
            $body
        })) {
            Ok(status) => status,
            Err(_) => gridcore_status::Panic,
        }
    };
}

/// Returns early with `NullParameter` when any pointer is NULL.
macro_rules! non_null {
    ($($p:expr),+) => {
        if false $(|| $p.is_null())+ {
            return gridcore_status::NullParameter;
        }
    };
}

/// Handles alive now: lets calls on freed or never-created handles fail cleanly instead of
/// touching memory that is not a mapper.
fn live() -> std::sync::MutexGuard<'static, HashSet<usize>> {
    static LIVE: OnceLock<Mutex<HashSet<usize>>> = OnceLock::new();
    // A poisoned lock only means a panic happened while it was held; the set is still sound.
    LIVE.get_or_init(|| Mutex::new(HashSet::new()))
        .lock()
        .unwrap_or_else(|e| e.into_inner())
}

fn is_live(m: *const gridcore_mapper) -> bool {
    live().contains(&(m as usize))
}

/// The caller's strided point buffer as a checked slice; `layout` is the ABI's
/// `[stride, x_offset, y_offset, z_offset, intensity_offset]`.
///
/// # Safety
/// `points` must point to `count` readable records of `stride` bytes (the last record needs
/// only the bytes its fields use).
unsafe fn strided<'a>(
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

/// Returns the library version as a static NUL-terminated string, e.g. "0.1.0".
#[no_mangle]
pub extern "C" fn gridcore_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// Writes the message of `status` into `buf` (`len` bytes), NUL-terminated and truncated to
/// fit; `*out_n` gets the number of bytes written before the NUL. Returns
/// `GRIDCORE_STATUS_BUFFER_TOO_SMALL` when the message was truncated.
///
/// # Safety
/// `buf` must be writable for `len` bytes; `out_n` must be writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_status_message(
    status: u32,
    buf: *mut c_char,
    len: usize,
    out_n: *mut usize,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(buf, out_n);
        let msg = match status {
            0 => gridcore_status::Ok.message(),
            1 => gridcore_status::NullParameter.message(),
            2 => gridcore_status::InvalidArgument.message(),
            3 => gridcore_status::BufferTooSmall.message(),
            4 => gridcore_status::InvalidHandle.message(),
            5 => gridcore_status::Panic.message(),
            6 => gridcore_status::SizeOverflow.message(),
            _ => "unknown status code",
        };
        if len == 0 {
            // SAFETY: out_n checked non-null.
            unsafe { *out_n = 0 };
            return gridcore_status::BufferTooSmall;
        }
        let n = msg.len().min(len - 1);
        // SAFETY: buf is writable for len bytes and n + 1 <= len.
        unsafe {
            std::ptr::copy_nonoverlapping(msg.as_ptr(), buf.cast::<u8>(), n);
            *buf.add(n) = 0;
            *out_n = n;
        }
        if n < msg.len() {
            gridcore_status::BufferTooSmall
        } else {
            gridcore_status::Ok
        }
    })
}

/// Creates a mapper in `mode` (`GRIDCORE_MODE_EXACT` or `GRIDCORE_MODE_POLAR`) whose stored
/// heights get `height_offset_m` added (0: sensor frame). Polar mode builds its lookup table
/// here (about half a second). On success `*out` holds the handle; free it with
/// `gridcore_mapper_free`.
///
/// # Safety
/// `out` must be writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_mapper_new(
    mode: u32,
    height_offset_m: f32,
    out: *mut *mut gridcore_mapper,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(out);
        if mode != GRIDCORE_MODE_EXACT && mode != GRIDCORE_MODE_POLAR {
            return gridcore_status::InvalidArgument;
        }
        let config = MapperConfig::default().with_height_offset(height_offset_m);
        let mapper = match GridMapper::new(
            vec![0.0f32; LAYERS_LEN].into_boxed_slice(),
            vec![0u32; SCRATCH_LEN].into_boxed_slice(),
            config,
        ) {
            Ok(m) => m,
            Err(e) => return e.into(),
        };
        let polar = if mode == GRIDCORE_MODE_POLAR {
            let cfg = PolarConfig::default();
            let built = PolarLut::<Box<[u32]>>::required_len(cfg)
                .and_then(|n| PolarLut::build(vec![0u32; n].into_boxed_slice(), cfg))
                .and_then(|lut| {
                    let n = PolarGrid::<Box<[f32]>>::required_len(cfg)?;
                    Ok((
                        lut,
                        PolarGrid::new(vec![0.0f32; n].into_boxed_slice(), cfg)?,
                    ))
                });
            match built {
                Ok(p) => Some(p),
                Err(e) => return e.into(),
            }
        } else {
            None
        };
        let handle = Box::into_raw(Box::new(gridcore_mapper {
            mapper,
            polar,
            last: gridcore_stats::default(),
        }));
        live().insert(handle as usize);
        // SAFETY: out checked non-null.
        unsafe { *out = handle };
        gridcore_status::Ok
    })
}

/// Frees a mapper. NULL is fine. A handle that was never created or was already freed is
/// ignored (detected, not undefined), but must not be relied on.
///
/// # Safety
/// `mapper` must not be in use by another thread.
#[no_mangle]
pub unsafe extern "C" fn gridcore_mapper_free(mapper: *mut gridcore_mapper) {
    let _ = std::panic::catch_unwind(|| {
        if !mapper.is_null() && live().remove(&(mapper as usize)) {
            // SAFETY: the handle was live, so it came from Box::into_raw in _new.
            drop(unsafe { Box::from_raw(mapper) });
        }
    });
}

/// Computes the five layers of one scan of `count` points read in place from `points`: each
/// record is `stride` bytes with f32 x, y, z and intensity at the given byte offsets (native
/// byte order). A `pcl::PointXYZI` array is `stride = 32`, offsets 0, 4, 8, 16; a
/// `sensor_msgs/PointCloud2` block is its `point_step` and field offsets. `count = 0` gives
/// empty layers (`points` may then be NULL). `out_stats` may be NULL.
///
/// # Safety
/// `mapper` must be a live handle; `points` must hold `count` records of `stride` bytes (the
/// last needs only the bytes its fields use); `out_stats`, if not NULL, must be writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_mapper_compute(
    mapper: *mut gridcore_mapper,
    points: *const u8,
    count: usize,
    stride: usize,
    x_offset: usize,
    y_offset: usize,
    z_offset: usize,
    intensity_offset: usize,
    out_stats: *mut gridcore_stats,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(mapper);
        if !is_live(mapper) {
            return gridcore_status::InvalidHandle;
        }
        let layout = [stride, x_offset, y_offset, z_offset, intensity_offset];
        // SAFETY: the caller's promise on `points`.
        let pts = match unsafe { strided(points, count, layout) } {
            Ok(p) => p,
            Err(s) => return s,
        };
        // SAFETY: live handle, exclusive use promised by the caller.
        let m = unsafe { &mut *mapper };
        let stats = match &mut m.polar {
            Some((lut, grid)) => match m.mapper.compute_polar(&pts, lut, grid) {
                Ok(s) => s,
                Err(e) => return e.into(),
            },
            None => m.mapper.compute_exact(&pts),
        };
        m.last = gridcore_stats {
            points: stats.points,
            used: stats.used,
            skipped_non_finite: stats.skipped_non_finite,
            outside_grid: stats.outside_grid,
        };
        if !out_stats.is_null() {
            // SAFETY: checked non-null; caller promises it is writable.
            unsafe { *out_stats = m.last };
        }
        gridcore_status::Ok
    })
}

fn layer_of(n: u32) -> Option<Layer> {
    Layer::ALL.get(n as usize).copied()
}

/// Copies layer `layer` (0-4) of the last scan into `out` (`len` floats, at least
/// `GRIDCORE_CELLS`), row-major; `*out_n` gets the number of floats written.
///
/// # Safety
/// `mapper` must be a live handle; `out` writable for `len` floats; `out_n` writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_mapper_layer(
    mapper: *const gridcore_mapper,
    layer: u32,
    out: *mut f32,
    len: usize,
    out_n: *mut usize,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(mapper, out, out_n);
        if !is_live(mapper) {
            return gridcore_status::InvalidHandle;
        }
        let Some(l) = layer_of(layer) else {
            return gridcore_status::InvalidArgument;
        };
        if len < CELLS {
            return gridcore_status::BufferTooSmall;
        }
        // SAFETY: live handle; out writable for len >= CELLS floats.
        unsafe {
            let src = (*mapper).mapper.layers().layer(l);
            std::ptr::copy_nonoverlapping(src.as_ptr(), out, src.len());
            *out_n = src.len();
        }
        gridcore_status::Ok
    })
}

/// Copies all five layers of the last scan into `out` (`len` floats, at least
/// `GRIDCORE_LAYERS * GRIDCORE_CELLS`), layer after layer, each row-major.
///
/// # Safety
/// As `gridcore_mapper_layer`.
#[no_mangle]
pub unsafe extern "C" fn gridcore_mapper_layers(
    mapper: *const gridcore_mapper,
    out: *mut f32,
    len: usize,
    out_n: *mut usize,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(mapper, out, out_n);
        if !is_live(mapper) {
            return gridcore_status::InvalidHandle;
        }
        if len < LAYERS_LEN {
            return gridcore_status::BufferTooSmall;
        }
        // SAFETY: live handle; out writable for len >= LAYERS_LEN floats.
        unsafe {
            let src = (*mapper).mapper.layers().as_slice();
            std::ptr::copy_nonoverlapping(src.as_ptr(), out, src.len());
            *out_n = src.len();
        }
        gridcore_status::Ok
    })
}

/// Borrows layer `layer` (0-4) of the last scan without copying: `*out_data` points to
/// `*out_len` (= `GRIDCORE_CELLS`) row-major floats owned by the mapper. The view stays valid
/// until the next `gridcore_mapper_compute` or `gridcore_mapper_free` on this mapper.
///
/// # Safety
/// `mapper` must be a live handle; `out_data` and `out_len` writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_mapper_layer_view(
    mapper: *const gridcore_mapper,
    layer: u32,
    out_data: *mut *const f32,
    out_len: *mut usize,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(mapper, out_data, out_len);
        if !is_live(mapper) {
            return gridcore_status::InvalidHandle;
        }
        let Some(l) = layer_of(layer) else {
            return gridcore_status::InvalidArgument;
        };
        // SAFETY: live handle; outputs checked non-null.
        unsafe {
            let src = (*mapper).mapper.layers().layer(l);
            *out_data = src.as_ptr();
            *out_len = src.len();
        }
        gridcore_status::Ok
    })
}

/// Copies the statistics of the last scan into `*out_stats`.
///
/// # Safety
/// `mapper` must be a live handle; `out_stats` writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_mapper_stats(
    mapper: *const gridcore_mapper,
    out_stats: *mut gridcore_stats,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(mapper, out_stats);
        if !is_live(mapper) {
            return gridcore_status::InvalidHandle;
        }
        // SAFETY: live handle; out_stats checked non-null.
        unsafe { *out_stats = (*mapper).last };
        gridcore_status::Ok
    })
}

/// Encodes a labelled scan as its sparse semantic grid: `labels[i]` is point `i`'s
/// SemanticKITTI label word (semantic label in the lower 16 bits); `out` (`len` bytes, at least
/// `GRIDCORE_CELLS`) gets one class id per cell (0 vehicle ... 11 terrain, 255 unlabeled), by
/// the weighted majority of the cell's labelled points. `*out_labelled` gets the number of
/// labelled cells. Points are read as in `gridcore_mapper_compute`.
///
/// # Safety
/// `points` as in `gridcore_mapper_compute`; `labels` readable for `count` values; `out`
/// writable for `len` bytes; `out_labelled` writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_encode_labels(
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
        non_null!(out, out_labelled);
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
        let labels: &[u32] = if count == 0 {
            &[]
        } else {
            // SAFETY: caller promises count readable u32 at labels (checked non-null).
            unsafe { std::slice::from_raw_parts(labels, count) }
        };
        // SAFETY: out writable for len >= CELLS bytes.
        let out = unsafe { std::slice::from_raw_parts_mut(out, len) };
        let mut counts = match ClassCounts::new(vec![0u16; CLASS_COUNTS_LEN]) {
            Ok(c) => c,
            Err(e) => return e.into(),
        };
        if let Err(e) = counts.add_points(&pts, labels, &LabelMap::default(), None, Select::All) {
            return e.into();
        }
        match counts.encode(out) {
            Ok(n) => {
                // SAFETY: checked non-null.
                unsafe { *out_labelled = n };
                gridcore_status::Ok
            }
            Err(e) => e.into(),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constants_match_the_core() {
        assert_eq!(GRIDCORE_CELLS, CELLS);
        assert_eq!(GRIDCORE_ROWS * GRIDCORE_COLS, CELLS);
        assert_eq!(GRIDCORE_LAYERS as usize, gridcore::LAYER_COUNT);
        assert_eq!(GRIDCORE_UNLABELED, gridcore::UNLABELED);
    }

    #[test]
    fn version_macros_match_cargo_toml() {
        let v =
            format!("{GRIDCORE_VERSION_MAJOR}.{GRIDCORE_VERSION_MINOR}.{GRIDCORE_VERSION_PATCH}");
        assert_eq!(v, env!("CARGO_PKG_VERSION"));
        let header = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../include/gridcore.h"
        ))
        .unwrap();
        for (name, value) in [
            ("GRIDCORE_VERSION_MAJOR", env!("CARGO_PKG_VERSION_MAJOR")),
            ("GRIDCORE_VERSION_MINOR", env!("CARGO_PKG_VERSION_MINOR")),
            ("GRIDCORE_VERSION_PATCH", env!("CARGO_PKG_VERSION_PATCH")),
        ] {
            assert!(
                header.contains(&format!("#define {name} {value}\n")),
                "{name} in include/gridcore.h is not {value}"
            );
        }
    }

    #[test]
    fn the_committed_header_is_what_cbindgen_generates() {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
        let out = std::process::Command::new("cbindgen")
            .current_dir(root)
            .args([
                "--config",
                "gridffi/cbindgen.toml",
                "--crate",
                "gridffi",
                "--output",
                "include/gridcore.h",
                "--verify",
            ])
            .output();
        match out {
            Err(_) => {
                use std::io::Write;
                let _ = writeln!(std::io::stderr(), "NOTICE: cbindgen not installed; header check skipped (apt-get install cbindgen)");
            }
            Ok(o) => assert!(
                o.status.success(),
                "include/gridcore.h differs from a fresh cbindgen run; regenerate it:\n  cbindgen --config gridffi/cbindgen.toml --crate gridffi --output include/gridcore.h\n{}",
                String::from_utf8_lossy(&o.stderr)
            ),
        }
    }

    #[test]
    fn status_messages_fit_and_truncate() {
        let mut buf = [0 as c_char; 64];
        let mut n = 0usize;
        // SAFETY: buf is 64 writable bytes, n is writable.
        let s = unsafe { gridcore_status_message(1, buf.as_mut_ptr(), buf.len(), &mut n) };
        assert_eq!(s, gridcore_status::Ok);
        assert_eq!(n, gridcore_status::NullParameter.message().len());
        // SAFETY: as above, with a 5-byte prefix of buf.
        let s = unsafe { gridcore_status_message(1, buf.as_mut_ptr(), 5, &mut n) };
        assert_eq!((s, n, buf[4]), (gridcore_status::BufferTooSmall, 4, 0));
    }
}
