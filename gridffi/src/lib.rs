//! The C ABI of gridcore, for C and C++ perception code (PCL, ROS 1). Packaged as
//! `libgridcore.a` / `libgridcore.so` with the generated header `include/gridcore.h`.
//!
//! Conventions (after rustls-ffi): every symbol starts with `gridcore_`; objects are opaque
//! handles made by a `_new` function and released by the matching `_free` (which accepts NULL);
//! every function but `_free` and `_version` returns a [`gridcore_status`], checks its pointers
//! for NULL, and catches panics (`GRIDCORE_STATUS_PANIC`). Bulk data goes through caller-owned
//! buffers as pointer + length, with an `out_n` for what was written.
//!
//! Handles are tokens, not addresses: each `_new` hands out a number never handed out before
//! (in this process), and the library keeps a table from token to object. A freed token stays
//! unknown for good, so a call on it returns `GRIDCORE_STATUS_INVALID_HANDLE` even after other
//! handles were made, and a second `_free` is a no-op: it can never reach another object.
//!
//! Threads: calls on one mapper (or encoder) are serialised by a lock inside it; distinct
//! handles run in parallel. Freeing a handle while another thread uses it is safe: the object
//! lives until that call returns. A view from `gridcore_mapper_layer_view` is valid until the
//! next `_compute` or `_free` on its mapper.
#![allow(non_camel_case_types)]

use gridcore::{
    ClassCounts, GridMapper, LabelMap, Layer, MapperConfig, PointLayout, PolarConfig, PolarGrid,
    PolarLut, Select, StridedPoints, CELLS, LAYERS_LEN,
};
use std::collections::HashMap;
use std::ffi::c_char;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};

/// Major version of the library (kept equal to Cargo.toml by a test).
pub const GRIDCORE_VERSION_MAJOR: u32 = 0;
/// Minor version of the library.
pub const GRIDCORE_VERSION_MINOR: u32 = 2;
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
    /// The handle was never created by this library, was already freed, or is of another kind.
    InvalidHandle = 4,
    /// A bug inside the library: a Rust panic was caught at the boundary.
    Panic = 5,
    /// A size computation overflowed (count * stride beyond the address space).
    SizeOverflow = 6,
    /// The library could not allocate the storage of a new object (nothing was made).
    OutOfMemory = 7,
    /// The model file cannot be read or loaded as an ONNX model (segmenter; the detail from
    /// `gridcore_last_error_message`).
    Model = 8,
    /// The model breaks the model contract, version 1 (segmenter; detail as above).
    Contract = 9,
    /// ONNX Runtime could not be found, fetched or loaded, or is older than 1.31 (segmenter;
    /// detail as above).
    Runtime = 10,
    /// The execution provider asked for is not in this build or this ONNX Runtime, and
    /// `GRIDCORE_SEGMENTER_REQUIRE_GPU` forbids the CPU fallback (segmenter; detail as above).
    Provider = 11,
    /// ONNX Runtime failed while running the model (segmenter; detail as above).
    Inference = 12,
}

impl gridcore_status {
    const ALL: [gridcore_status; 13] = [
        gridcore_status::Ok,
        gridcore_status::NullParameter,
        gridcore_status::InvalidArgument,
        gridcore_status::BufferTooSmall,
        gridcore_status::InvalidHandle,
        gridcore_status::Panic,
        gridcore_status::SizeOverflow,
        gridcore_status::OutOfMemory,
        gridcore_status::Model,
        gridcore_status::Contract,
        gridcore_status::Runtime,
        gridcore_status::Provider,
        gridcore_status::Inference,
    ];

    fn message(self) -> &'static str {
        match self {
            gridcore_status::Ok => "ok",
            gridcore_status::NullParameter => "a required pointer argument was NULL",
            gridcore_status::InvalidArgument => "an argument is out of range",
            gridcore_status::BufferTooSmall => "an output buffer is too small",
            gridcore_status::InvalidHandle => {
                "the handle was never created, was already freed, or is of another kind"
            }
            gridcore_status::Panic => "internal error: a panic was caught at the library boundary",
            gridcore_status::SizeOverflow => "a size computation overflowed",
            gridcore_status::OutOfMemory => "not enough memory for the new object",
            gridcore_status::Model => "the model file cannot be loaded as an ONNX model",
            gridcore_status::Contract => "the model breaks the model contract (version 1)",
            gridcore_status::Runtime => "ONNX Runtime cannot be found, loaded, or is too old",
            gridcore_status::Provider => "the execution provider asked for is not available",
            gridcore_status::Inference => "ONNX Runtime failed while running the model",
        }
    }
}

impl From<gridcore::Error> for gridcore_status {
    fn from(e: gridcore::Error) -> Self {
        match e {
            gridcore::Error::BufferTooShort => gridcore_status::BufferTooSmall,
            gridcore::Error::OutOfMemory => gridcore_status::OutOfMemory,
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

/// A grid mapper: storage for one grid map (14 MB; 3.3 MB more in polar mode, plus the 7.2 MB
/// lookup table unless it shares one) reused scan after scan. Opaque handle.
pub struct gridcore_mapper {
    _opaque: [u8; 0],
}

/// The polar lookup table (7.2 MB, about half a second to build), shareable read-only by any
/// number of polar mappers, also across threads. Opaque handle.
pub struct gridcore_polar_table {
    _opaque: [u8; 0],
}

/// Storage for label encoding (12 MB of per-cell class counts) reused call after call. Opaque
/// handle.
pub struct gridcore_encoder {
    _opaque: [u8; 0],
}

type Lut = PolarLut<Box<[u32]>>;
/// A polar mapper's table (shared) and its own polar grid.
type Polar = (Arc<Lut>, PolarGrid<Box<[f32]>>);

/// What a mapper handle stands for.
struct MapperState {
    mapper: GridMapper<Box<[f32]>, Box<[u32]>>,
    polar: Option<Polar>,
    last: gridcore_stats,
    /// Storage of the parts beyond the first of `gridcore_mapper_compute_parallel`.
    extra: Vec<f32>,
}

/// Runs each phase's tasks on up to `threads` scoped threads (the calling one among them),
/// each taking the next task not yet taken.
struct ScopedThreads {
    threads: usize,
}

impl gridcore::Parallel for ScopedThreads {
    fn run_tasks<T: gridcore::Task>(&self, tasks: &mut [T]) {
        let helpers = self.threads.min(tasks.len()).saturating_sub(1);
        let queue = Mutex::new(tasks.iter_mut());
        let work = || loop {
            let next = lock(&queue).next();
            match next {
                Some(t) => t.run(),
                None => break,
            }
        };
        std::thread::scope(|s| {
            for _ in 0..helpers {
                s.spawn(work);
            }
            work();
        });
    }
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

/// Takes a lock whether or not a panic poisoned it: every object behind one is left in a sound
/// state by the code that holds it (a panic there is reported as `GRIDCORE_STATUS_PANIC`).
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The next token: never zero (NULL), never repeated within the process (a 64-bit counter does
/// not wrap; on a 32-bit target it would after 2^32 handles).
fn next_token() -> usize {
    static NEXT: AtomicUsize = AtomicUsize::new(1);
    loop {
        let t = NEXT.fetch_add(1, Ordering::Relaxed);
        if t != 0 {
            return t;
        }
    }
}

/// The live objects of one kind, by token.
struct Registry<T>(OnceLock<Mutex<HashMap<usize, Arc<T>>>>);

impl<T> Registry<T> {
    const fn new() -> Self {
        Self(OnceLock::new())
    }

    fn table(&self) -> MutexGuard<'_, HashMap<usize, Arc<T>>> {
        lock(self.0.get_or_init(|| Mutex::new(HashMap::new())))
    }

    /// Stores `value` and returns its token as the handle pointer `H`. The pointer is a number
    /// only: the library never dereferences a handle.
    fn insert<H>(&self, value: T) -> *mut H {
        let token = next_token();
        self.table().insert(token, Arc::new(value));
        std::ptr::without_provenance_mut(token)
    }

    fn get<H>(&self, handle: *const H) -> Option<Arc<T>> {
        self.table().get(&handle.addr()).cloned()
    }

    fn remove<H>(&self, handle: *const H) -> Option<Arc<T>> {
        self.table().remove(&handle.addr())
    }
}

static MAPPERS: Registry<Mutex<MapperState>> = Registry::new();
static TABLES: Registry<Lut> = Registry::new();
static ENCODERS: Registry<Mutex<EncoderState>> = Registry::new();

/// What an encoder handle stands for: class counts kept all zero between calls.
struct EncoderState {
    counts: ClassCounts<Box<[u16]>>,
    /// Set while a call may have left counts behind (a panic inside one): the next call then
    /// clears all 12 MB instead of the cells its points touched.
    dirty: bool,
}

/// Returns early with `InvalidHandle` unless `$h` is a live handle of `$registry`; else the
/// object.
macro_rules! live {
    ($registry:expr, $h:expr) => {
        match $registry.get($h) {
            Some(object) => object,
            None => return gridcore_status::InvalidHandle,
        }
    };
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
        let msg = gridcore_status::ALL
            .iter()
            .find(|s| **s as u32 == status)
            .map_or("unknown status code", |s| s.message());
        // SAFETY: the caller's promise.
        unsafe { write_message(msg, buf, len, out_n) }
    })
}

/// Writes `msg` into `buf` (`len` bytes), NUL-terminated and truncated to fit; `*out_n` gets
/// the bytes written before the NUL. `BufferTooSmall` when truncated.
///
/// # Safety
/// `buf` writable for `len` bytes; `out_n` writable.
unsafe fn write_message(
    msg: &str,
    buf: *mut c_char,
    len: usize,
    out_n: *mut usize,
) -> gridcore_status {
    if len == 0 {
        // SAFETY: out_n writable.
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
}

/// A mapper whose stored heights get `height_offset_m` added, with the given polar table or
/// none (exact mode).
fn new_mapper(
    height_offset_m: f32,
    table: Option<Arc<Lut>>,
    out: *mut *mut gridcore_mapper,
) -> gridcore_status {
    let config = MapperConfig::default().with_height_offset(height_offset_m);
    let mapper = match GridMapper::new_boxed(config) {
        Ok(m) => m,
        Err(e) => return e.into(),
    };
    let polar = match table {
        Some(lut) => match PolarGrid::new_boxed(lut.config()) {
            Ok(grid) => Some((lut, grid)),
            Err(e) => return e.into(),
        },
        None => None,
    };
    let handle = MAPPERS.insert(Mutex::new(MapperState {
        mapper,
        polar,
        last: gridcore_stats::default(),
        extra: Vec::new(),
    }));
    // SAFETY: the callers checked out non-null.
    unsafe { *out = handle };
    gridcore_status::Ok
}

/// Creates a mapper in `mode` (`GRIDCORE_MODE_EXACT` or `GRIDCORE_MODE_POLAR`) whose stored
/// heights get `height_offset_m` added (0: sensor frame). Polar mode builds a lookup table of
/// its own here (about half a second); to share one between mappers use
/// `gridcore_polar_table_new` and `gridcore_mapper_new_polar`. On success `*out` holds the
/// handle; free it with `gridcore_mapper_free`.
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
        if !height_offset_m.is_finite() {
            return gridcore_status::InvalidArgument;
        }
        let table = if mode == GRIDCORE_MODE_POLAR {
            match Lut::new_boxed(PolarConfig::default()) {
                Ok(lut) => Some(Arc::new(lut)),
                Err(e) => return e.into(),
            }
        } else {
            None
        };
        new_mapper(height_offset_m, table, out)
    })
}

/// Creates a polar-mode mapper that uses `table` (made by `gridcore_polar_table_new`) instead
/// of building its own: mappers made this way share one table. The mapper keeps the table
/// alive, so `gridcore_polar_table_free` may come before the mapper's `_free`.
///
/// # Safety
/// `out` must be writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_mapper_new_polar(
    table: *const gridcore_polar_table,
    height_offset_m: f32,
    out: *mut *mut gridcore_mapper,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(table, out);
        let lut = live!(TABLES, table);
        // A non-finite offset is refused by gridcore (InvalidConfig -> InvalidArgument).
        new_mapper(height_offset_m, Some(lut), out)
    })
}

/// Frees a mapper. NULL is fine. A handle that was never created or was already freed is
/// ignored (detected, never dereferenced).
#[no_mangle]
pub extern "C" fn gridcore_mapper_free(mapper: *mut gridcore_mapper) {
    let _ = std::panic::catch_unwind(|| drop(MAPPERS.remove(mapper)));
}

/// Builds the polar lookup table of the default polar configuration (about half a second) for
/// `gridcore_mapper_new_polar`. On success `*out` holds the handle; free it with
/// `gridcore_polar_table_free`.
///
/// # Safety
/// `out` must be writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_polar_table_new(
    out: *mut *mut gridcore_polar_table,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(out);
        match Lut::new_boxed(PolarConfig::default()) {
            Ok(lut) => {
                // SAFETY: out checked non-null.
                unsafe { *out = TABLES.insert(lut) };
                gridcore_status::Ok
            }
            Err(e) => e.into(),
        }
    })
}

/// Releases the caller's handle on a polar table (NULL, freed and never-created handles are
/// ignored). Mappers made from it keep using it; its memory goes with the last of them.
#[no_mangle]
pub extern "C" fn gridcore_polar_table_free(table: *mut gridcore_polar_table) {
    let _ = std::panic::catch_unwind(|| drop(TABLES.remove(table)));
}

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
        let stats = match &mut m.polar {
            Some((lut, grid)) => m.mapper.compute_polar(&pts, lut, grid),
            None => m.mapper.compute_exact(&pts),
        };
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
        let (mode, config) = match &m.polar {
            Some((lut, _)) => (gridcore::Mode::Polar, lut.config()),
            None => (gridcore::Mode::Exact, PolarConfig::default()),
        };
        let need = match gridcore::parallel_extra_len(mode, parts, config) {
            Ok(n) => n,
            Err(e) => return e.into(),
        };
        if m.extra.len() < need {
            if m.extra.try_reserve_exact(need - m.extra.len()).is_err() {
                return gridcore_status::OutOfMemory;
            }
            m.extra.resize(need, 0.0);
        }
        let run = ScopedThreads { threads: parts };
        let stats = match &mut m.polar {
            Some((lut, grid)) => {
                m.mapper
                    .compute_polar_parallel(&pts, lut, grid, &mut m.extra, parts, &run)
            }
            None => m
                .mapper
                .compute_exact_parallel(&pts, &mut m.extra, parts, &run),
        };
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

// After the macros above, which it uses.
#[cfg(feature = "infer")]
mod infer;
#[cfg(feature = "infer")]
pub use infer::*;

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
        // Into a temporary file and compared here: `cbindgen --verify` rewrites the file it
        // checks, so a second run would pass on the header the first one regenerated.
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
        let fresh = std::env::temp_dir().join(format!("gridcore-{}.h", std::process::id()));
        let out = std::process::Command::new("cbindgen")
            .current_dir(root)
            .args([
                "--config",
                "gridffi/cbindgen.toml",
                "--crate",
                "gridffi",
                "--quiet",
            ])
            .arg("--output")
            .arg(&fresh)
            .output();
        match out {
            Err(_) => {
                use std::io::Write;
                assert!(
                    std::env::var("CI").as_deref() != Ok("true"),
                    "cbindgen not installed (CI=true: every dependency must be there)"
                );
                let _ = writeln!(std::io::stderr(), "NOTICE: cbindgen not installed; header check skipped (apt-get install cbindgen)");
            }
            Ok(o) => {
                assert!(
                    o.status.success(),
                    "cbindgen failed:\n{}",
                    String::from_utf8_lossy(&o.stderr)
                );
                let generated = std::fs::read(&fresh).unwrap();
                let _ = std::fs::remove_file(&fresh);
                let committed = std::fs::read(format!("{root}/include/gridcore.h")).unwrap();
                assert!(
                    generated == committed,
                    "include/gridcore.h differs from a fresh cbindgen run; regenerate it:\n  cbindgen --config gridffi/cbindgen.toml --crate gridffi --output include/gridcore.h"
                );
            }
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

    const KITTI: [usize; 5] = [16, 0, 4, 8, 12];

    fn scan() -> Vec<u8> {
        [3.0f32, 0.0, -1.0, 0.5, -10.0, 20.0, 1.0, 0.1]
            .iter()
            .flat_map(|v| v.to_ne_bytes())
            .collect()
    }

    fn compute(m: *mut gridcore_mapper, bytes: &[u8], count: usize) -> gridcore_status {
        let [s, x, y, z, i] = KITTI;
        let mut stats = gridcore_stats::default();
        // SAFETY: bytes holds count KITTI records; stats is writable.
        unsafe { gridcore_mapper_compute(m, bytes.as_ptr(), count, s, x, y, z, i, &mut stats) }
    }

    fn new_exact() -> *mut gridcore_mapper {
        let mut m = std::ptr::null_mut();
        // SAFETY: m is writable.
        assert_eq!(
            unsafe { gridcore_mapper_new(GRIDCORE_MODE_EXACT, 0.0, &mut m) },
            gridcore_status::Ok
        );
        m
    }

    #[test]
    fn a_stale_handle_never_reaches_a_newer_mapper() {
        let bytes = scan();
        let a = new_exact();
        gridcore_mapper_free(a);
        let b = new_exact();
        assert_ne!(a, b, "a freed token is never handed out again");
        assert_eq!(compute(a, &bytes, 2), gridcore_status::InvalidHandle);
        assert_eq!(compute(b, &bytes, 1), gridcore_status::Ok);
        gridcore_mapper_free(a);
        let mut stats = gridcore_stats::default();
        // SAFETY: stats is writable.
        assert_eq!(
            unsafe { gridcore_mapper_stats(b, &mut stats) },
            gridcore_status::Ok,
            "a double free of a must leave b alive"
        );
        assert_eq!(stats.points, 1);
        gridcore_mapper_free(b);
    }

    #[test]
    fn free_while_another_thread_computes_is_sound() {
        let bytes = scan();
        let m = new_exact();
        let token = m.addr();
        let worker = std::thread::spawn(move || {
            let bytes = scan();
            let m = std::ptr::without_provenance_mut::<gridcore_mapper>(token);
            let mut results = Vec::new();
            for _ in 0..20 {
                results.push(compute(m, &bytes, 2));
            }
            results
        });
        assert_eq!(compute(m, &bytes, 2), gridcore_status::Ok);
        gridcore_mapper_free(m);
        let results = worker.join().unwrap();
        // Every call either ran on the live mapper or saw the freed handle; once freed, always.
        let first_stale = results
            .iter()
            .position(|s| *s == gridcore_status::InvalidHandle)
            .unwrap_or(results.len());
        assert!(results[..first_stale]
            .iter()
            .all(|s| *s == gridcore_status::Ok));
        assert!(results[first_stale..]
            .iter()
            .all(|s| *s == gridcore_status::InvalidHandle));
    }

    #[test]
    fn a_shared_table_gives_the_layers_of_an_own_table() {
        let bytes = scan();
        let mut table = std::ptr::null_mut();
        let (mut shared, mut own) = (std::ptr::null_mut(), std::ptr::null_mut());
        // SAFETY: all outputs are writable.
        unsafe {
            assert_eq!(gridcore_polar_table_new(&mut table), gridcore_status::Ok);
            assert_eq!(
                gridcore_mapper_new_polar(table, 0.5, &mut shared),
                gridcore_status::Ok
            );
            assert_eq!(
                gridcore_mapper_new(GRIDCORE_MODE_POLAR, 0.5, &mut own),
                gridcore_status::Ok
            );
        }
        gridcore_polar_table_free(table);
        let mut layers = [vec![0f32; LAYERS_LEN], vec![1f32; LAYERS_LEN]];
        for (m, out) in [shared, own].into_iter().zip(layers.iter_mut()) {
            assert_eq!(compute(m, &bytes, 2), gridcore_status::Ok);
            let mut n = 0;
            // SAFETY: out holds LAYERS_LEN floats; n is writable.
            let s = unsafe { gridcore_mapper_layers(m, out.as_mut_ptr(), out.len(), &mut n) };
            assert_eq!((s, n), (gridcore_status::Ok, LAYERS_LEN));
            gridcore_mapper_free(m);
        }
        let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert!(bits(&layers[0]) == bits(&layers[1]));
        let obs = &layers[0][Layer::Observability.offset()..][..CELLS];
        assert!(obs.iter().sum::<f32>() > 0.0);
    }

    #[test]
    fn every_status_has_its_own_message() {
        let mut seen = std::collections::HashSet::new();
        for s in gridcore_status::ALL {
            assert!(seen.insert(s.message()), "{s:?}");
        }
        assert_eq!(
            gridcore_status::ALL.len(),
            gridcore_status::Inference as usize + 1
        );
    }
}
