//! A mapper's calls per scan: the layers of one scan, on the calling thread or on several, and
//! the layers and statistics it leaves for the caller.

use crate::boundary::lock;
use crate::gridcore_status;
use crate::mapper::{gridcore_mapper, gridcore_stats, MapperState, MAPPERS};
use crate::points::strided;
use crate::threads::ScopedThreads;
use gridcore::{Layer, LAYERS_LEN};

/// Computes the five layers of one scan of `count` points read in place from `points`: each
/// record is `stride` bytes with f32 x, y, z and intensity at the given byte offsets (native
/// byte order). A `pcl::PointXYZI` array is `stride = 32`, offsets 0, 4, 8, 16; a
/// `sensor_msgs/PointCloud2` block is its `point_step` and field offsets. `count = 0` gives
/// empty layers (`points` may then be NULL). `out_stats` may be NULL.
///
/// # Safety
/// `points` must hold `count` records of `stride` bytes (the last needs only the bytes its
/// fields use); `out_stats`, if not NULL, must be writable.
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
        let object = live!(MAPPERS, mapper);
        let layout = [stride, x_offset, y_offset, z_offset, intensity_offset];
        // SAFETY: the caller's promise on `points`.
        let pts = match unsafe { strided(points, count, layout) } {
            Ok(p) => p,
            Err(s) => return s,
        };
        let mut guard = lock(&object);
        let m = &mut *guard;
        let stats = fastest_compute(&mut m.mapper, &pts);
        // SAFETY: the caller's promise on out_stats.
        unsafe { record(m, stats, out_stats) }
    })
}

/// Keeps a scan's statistics in the mapper and copies them to `out_stats` (if not NULL).
///
/// # Safety
/// `out_stats` NULL or writable.
unsafe fn record(
    m: &mut MapperState,
    stats: Result<gridcore::ScanStats, gridcore::Error>,
    out_stats: *mut gridcore_stats,
) -> gridcore_status {
    let stats = match stats {
        Ok(s) => s,
        Err(e) => return e.into(),
    };
    m.last = gridcore_stats {
        points: stats.points,
        used: stats.used,
        skipped_non_finite: stats.skipped_non_finite,
        outside_grid: stats.outside_grid,
    };
    if !out_stats.is_null() {
        // SAFETY: checked non-null; the caller promises it is writable.
        unsafe { *out_stats = m.last };
    }
    gridcore_status::Ok
}

/// As `gridcore_mapper_compute`, with the scan split into `threads` parts (1 to 16) computed
/// on as many threads (the calling one and `threads - 1` started for the call): the same
/// layers, bit for bit. In exact mode the first call with a thread count allocates the parts'
/// storage (6 MB per part beyond the first: two planes and space to sort its points), kept
/// for later calls; polar mode needs none.
/// `threads = 1` is `gridcore_mapper_compute`.
///
/// # Safety
/// As `gridcore_mapper_compute`.
#[no_mangle]
pub unsafe extern "C" fn gridcore_mapper_compute_parallel(
    mapper: *mut gridcore_mapper,
    points: *const u8,
    count: usize,
    stride: usize,
    x_offset: usize,
    y_offset: usize,
    z_offset: usize,
    intensity_offset: usize,
    threads: u32,
    out_stats: *mut gridcore_stats,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(mapper);
        let object = live!(MAPPERS, mapper);
        let parts = threads as usize;
        if parts == 0 || parts > gridcore::MAX_PARTS {
            return gridcore_status::InvalidArgument;
        }
        let layout = [stride, x_offset, y_offset, z_offset, intensity_offset];
        // SAFETY: the caller's promise on `points`.
        let pts = match unsafe { strided(points, count, layout) } {
            Ok(p) => p,
            Err(s) => return s,
        };
        let mut guard = lock(&object);
        let m = &mut *guard;
        // The parts' storage grows on the first call with more parts (exact mode); a failed
        // allocation is `OutOfMemory`, the mapper unchanged.
        let stats = m
            .mapper
            .compute_parallel(&pts, parts, &ScopedThreads { threads: parts });
        // SAFETY: the caller's promise on out_stats.
        unsafe { record(m, stats, out_stats) }
    })
}

fn layer_of(n: u32) -> Option<Layer> {
    Layer::ALL.get(n as usize).copied()
}

/// Copies `src` to the caller's `out` (`len` floats) and sets `*out_n`.
///
/// # Safety
/// `out` writable for `len` floats, `out_n` writable.
unsafe fn copy_out(src: &[f32], out: *mut f32, len: usize, out_n: *mut usize) -> gridcore_status {
    if len < src.len() {
        return gridcore_status::BufferTooSmall;
    }
    // SAFETY: out writable for len >= src.len() floats; out_n writable.
    unsafe {
        std::ptr::copy_nonoverlapping(src.as_ptr(), out, src.len());
        *out_n = src.len();
    }
    gridcore_status::Ok
}

/// Copies layer `layer` (0-4) of the last scan into `out` (`len` floats, at least
/// `GRIDCORE_CELLS`), row-major; `*out_n` gets the number of floats written.
///
/// # Safety
/// `out` writable for `len` floats; `out_n` writable.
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
        let object = live!(MAPPERS, mapper);
        let Some(l) = layer_of(layer) else {
            return gridcore_status::InvalidArgument;
        };
        let m = lock(&object);
        // SAFETY: the caller's promise on out and out_n.
        unsafe { copy_out(m.mapper.layers().layer(l), out, len, out_n) }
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
        let object = live!(MAPPERS, mapper);
        let m = lock(&object);
        let src = m.mapper.layers().as_slice();
        if src.len() != LAYERS_LEN {
            return gridcore_status::Panic;
        }
        // SAFETY: the caller's promise on out and out_n.
        unsafe { copy_out(src, out, len, out_n) }
    })
}

/// Borrows layer `layer` (0-4) of the last scan without copying: `*out_data` points to
/// `*out_len` (= `GRIDCORE_CELLS`) row-major floats owned by the mapper. The view stays valid
/// until the next `gridcore_mapper_compute` or `gridcore_mapper_free` on this mapper.
///
/// # Safety
/// `out_data` and `out_len` writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_mapper_layer_view(
    mapper: *const gridcore_mapper,
    layer: u32,
    out_data: *mut *const f32,
    out_len: *mut usize,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(mapper, out_data, out_len);
        let object = live!(MAPPERS, mapper);
        let Some(l) = layer_of(layer) else {
            return gridcore_status::InvalidArgument;
        };
        let m = lock(&object);
        // The layers live in the mapper's boxed storage, which never moves while it exists.
        let src = m.mapper.layers().layer(l);
        // SAFETY: outputs checked non-null.
        unsafe {
            *out_data = src.as_ptr();
            *out_len = src.len();
        }
        gridcore_status::Ok
    })
}

/// Copies the statistics of the last scan into `*out_stats`.
///
/// # Safety
/// `out_stats` writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_mapper_stats(
    mapper: *const gridcore_mapper,
    out_stats: *mut gridcore_stats,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(mapper, out_stats);
        let object = live!(MAPPERS, mapper);
        let last = lock(&object).last;
        // SAFETY: out_stats checked non-null.
        unsafe { *out_stats = last };
        gridcore_status::Ok
    })
}

/// `OwnedMapper::compute`, or its AVX2 copy (the same bits) where the CPU has AVX2, FMA and
/// BMI1/2 and `GRIDCORE_NO_AVX2` is not set (`gridcore::isa::avx2_available`).
fn fastest_compute(
    mapper: &mut gridcore::OwnedMapper,
    points: &gridcore::StridedPoints<'_>,
) -> Result<gridcore::ScanStats, gridcore::Error> {
    #[cfg(target_arch = "x86_64")]
    if gridcore::isa::avx2_available() {
        // SAFETY: the CPU has every target feature of the copy (detected at run time).
        return unsafe { mapper.compute_avx2(points) };
    }
    mapper.compute(points)
}
