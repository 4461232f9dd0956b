//! The segmenter (feature `infer`): a contract-v1 or v2 model run by gridinfer on a mapper's layers
//! or on layers the caller holds. The header declares these functions inside
//! `#if defined(GRIDCORE_INFER)`; the package built with the feature defines it.

use crate::boundary::lock;
use crate::gridcore_status;
use crate::handles::Registry;
use crate::mapper::{gridcore_mapper, MAPPERS};
use crate::status::write_message;
use gridcore::{CELLS, LAYERS_LEN};
use gridinfer::{Provider, Segmenter, SegmenterOptions};
use std::cell::RefCell;
use std::ffi::c_char;
use std::ffi::CStr;
use std::sync::Mutex;

/// Execution provider: the best this library and its ONNX Runtime have (TensorRT, CUDA, then
/// the CPU, falling back with a warning on stderr).
pub const GRIDCORE_PROVIDER_AUTO: u32 = 0;
/// Execution provider: ONNX Runtime's CPU provider.
pub const GRIDCORE_PROVIDER_CPU: u32 = 1;
/// Execution provider: CUDA (a library built with gridffi's `cuda` feature and an ONNX Runtime
/// with CUDA, e.g. the onnxruntime-gpu wheel's, through `ORT_DYLIB_PATH`).
pub const GRIDCORE_PROVIDER_CUDA: u32 = 2;
/// Execution provider: TensorRT (feature `tensorrt`), with CUDA and the CPU behind it.
pub const GRIDCORE_PROVIDER_TENSORRT: u32 = 3;
/// Flag of `gridcore_segmenter_new`: a GPU provider that cannot be used is the error
/// `GRIDCORE_STATUS_PROVIDER` instead of a warning and the CPU.
pub const GRIDCORE_SEGMENTER_REQUIRE_GPU: u32 = 1;

/// A segmenter: a contract-v1 or v2 model in an ONNX Runtime session with its input and output
/// tensors, reused call after call. Opaque handle.
pub struct gridcore_segmenter {
    _opaque: [u8; 0],
}

static SEGMENTERS: Registry<Mutex<Segmenter>> = Registry::new();

thread_local! {
    /// The message of the last segmenter error on this thread.
    static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
}

/// Records `e` as this thread's last error and returns its status.
fn failed(e: gridinfer::Error) -> gridcore_status {
    let status = match &e {
        gridinfer::Error::Runtime(_) => gridcore_status::Runtime,
        gridinfer::Error::Model(_) => gridcore_status::Model,
        gridinfer::Error::Contract(_) => gridcore_status::Contract,
        gridinfer::Error::Provider(_) => gridcore_status::Provider,
        gridinfer::Error::Buffer(_) => gridcore_status::BufferTooSmall,
        _ => gridcore_status::Inference,
    };
    LAST_ERROR.with(|m| *m.borrow_mut() = e.to_string());
    status
}

/// A C string argument as UTF-8, or the status to return.
///
/// # Safety
/// `s` is NULL or a NUL-terminated string.
unsafe fn text<'a>(s: *const c_char, what: &str) -> Result<Option<&'a str>, gridcore_status> {
    if s.is_null() {
        return Ok(None);
    }
    // SAFETY: the caller's promise.
    match unsafe { CStr::from_ptr(s) }.to_str() {
        Ok(t) => Ok(Some(t)),
        Err(_) => {
            LAST_ERROR.with(|m| *m.borrow_mut() = format!("{what} is not UTF-8"));
            Err(gridcore_status::InvalidArgument)
        }
    }
}

/// Writes the message of the last failed segmenter call on this thread (which file, what is
/// wrong with it, the ONNX Runtime found and the one needed, ...) into `buf` (`len` bytes),
/// NUL-terminated and truncated to fit; `*out_n` gets its length. Empty when no segmenter call
/// on this thread has failed. Returns `GRIDCORE_STATUS_BUFFER_TOO_SMALL` when truncated.
///
/// # Safety
/// `buf` writable for `len` bytes, `out_n` writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_last_error_message(
    buf: *mut c_char,
    len: usize,
    out_n: *mut usize,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(buf, out_n);
        let msg = LAST_ERROR.with(|m| m.borrow().clone());
        // SAFETY: the caller's promise.
        unsafe { write_message(&msg, buf, len, out_n) }
    })
}

/// Loads the model at `model_path` (a NUL-terminated UTF-8 path) and checks it against the model
/// contract (version 1 or 2), in ONNX Runtime 1.31 from `ORT_DYLIB_PATH` (the library fetches
/// nothing: `semgrid` fetches the onnxruntime wheel's library once, or bring your own).
/// `provider` is a `GRIDCORE_PROVIDER_*`, `device_id` the GPU, `intra_threads` ONNX Runtime's
/// threads (0: all cores), `flags` 0 or `GRIDCORE_SEGMENTER_REQUIRE_GPU`, `tensorrt_cache` a
/// folder for TensorRT's engines or NULL. A file that breaks the contract is
/// `GRIDCORE_STATUS_CONTRACT`; every failure leaves its detail for
/// `gridcore_last_error_message`. On success `*out` holds the handle; free it with
/// `gridcore_segmenter_free`.
///
/// # Safety
/// `model_path` and `tensorrt_cache` (if not NULL) NUL-terminated; `out` writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_segmenter_new(
    model_path: *const c_char,
    provider: u32,
    device_id: i32,
    intra_threads: u32,
    flags: u32,
    tensorrt_cache: *const c_char,
    out: *mut *mut gridcore_segmenter,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(model_path, out);
        if flags & !GRIDCORE_SEGMENTER_REQUIRE_GPU != 0 {
            return gridcore_status::InvalidArgument;
        }
        let name = match provider {
            GRIDCORE_PROVIDER_AUTO => "auto",
            GRIDCORE_PROVIDER_CPU => "cpu",
            GRIDCORE_PROVIDER_CUDA => "cuda",
            GRIDCORE_PROVIDER_TENSORRT => "tensorrt",
            _ => return gridcore_status::InvalidArgument,
        };
        let provider: Provider = match name.parse() {
            Ok(p) => p,
            Err(e) => return failed(e),
        };
        // SAFETY: the caller's promise on both strings.
        let (path, cache) = match unsafe {
            (
                text(model_path, "model_path"),
                text(tensorrt_cache, "tensorrt_cache"),
            )
        } {
            (Ok(Some(p)), Ok(c)) => (p, c),
            (Err(s), _) | (_, Err(s)) => return s,
            (Ok(None), _) => return gridcore_status::NullParameter,
        };
        // The fallback warning on stderr, unless the host has a `log` logger of its own.
        gridinfer::log_warnings_to_stderr();
        let mut options = SegmenterOptions::default()
            .with_provider(provider)
            .with_device_id(device_id)
            .with_intra_threads(intra_threads as usize)
            .with_require_gpu(flags & GRIDCORE_SEGMENTER_REQUIRE_GPU != 0);
        if let Some(dir) = cache {
            options = options.with_tensorrt_cache(dir);
        }
        match Segmenter::try_new(path.as_ref(), options) {
            Ok(seg) => {
                // SAFETY: out checked non-null.
                unsafe { *out = SEGMENTERS.insert(Mutex::new(seg)) };
                gridcore_status::Ok
            }
            Err(e) => failed(e),
        }
    })
}

/// Frees a segmenter. NULL, freed and never-created handles are ignored.
#[no_mangle]
pub extern "C" fn gridcore_segmenter_free(segmenter: *mut gridcore_segmenter) {
    let _ = std::panic::catch_unwind(|| drop(SEGMENTERS.remove(segmenter)));
}

/// `*out_provider` gets the provider the segmenter runs on (`GRIDCORE_PROVIDER_CPU`, `_CUDA` or
/// `_TENSORRT`: what `_AUTO` or a fallback came to).
///
/// # Safety
/// `out_provider` writable.
#[no_mangle]
pub unsafe extern "C" fn gridcore_segmenter_provider(
    segmenter: *const gridcore_segmenter,
    out_provider: *mut u32,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(segmenter, out_provider);
        let object = live!(SEGMENTERS, segmenter);
        let provider = lock(&object).provider();
        let p = match provider {
            Provider::Cuda => GRIDCORE_PROVIDER_CUDA,
            Provider::TensorRt => GRIDCORE_PROVIDER_TENSORRT,
            _ => GRIDCORE_PROVIDER_CPU,
        };
        // SAFETY: checked non-null.
        unsafe { *out_provider = p };
        gridcore_status::Ok
    })
}

/// The caller's output buffers as slices: `classes` (`classes_len` bytes, at least
/// `batch * GRIDCORE_CELLS`) and `probabilities` (NULL, or `probabilities_len` floats, at least
/// `batch * 12 * GRIDCORE_CELLS`); only those lengths are touched.
///
/// # Safety
/// As the segment functions promise on their buffers.
unsafe fn outputs<'a>(
    batch: usize,
    classes: *mut u8,
    classes_len: usize,
    probabilities: *mut f32,
    probabilities_len: usize,
) -> Result<(&'a mut [u8], Option<&'a mut [f32]>), gridcore_status> {
    let cells = batch
        .checked_mul(CELLS)
        .ok_or(gridcore_status::SizeOverflow)?;
    let values = cells
        .checked_mul(gridcore::CLASSES)
        .filter(|n| n.checked_mul(4).is_some_and(|b| b <= isize::MAX as usize))
        .ok_or(gridcore_status::SizeOverflow)?;
    if classes_len < cells || (!probabilities.is_null() && probabilities_len < values) {
        return Err(gridcore_status::BufferTooSmall);
    }
    // SAFETY: the caller promises classes_len >= cells writable bytes.
    let classes = unsafe { std::slice::from_raw_parts_mut(classes, cells) };
    let probabilities = if probabilities.is_null() {
        None
    } else {
        // SAFETY: the caller promises probabilities_len >= values writable floats.
        Some(unsafe { std::slice::from_raw_parts_mut(probabilities, values) })
    };
    Ok((classes, probabilities))
}

/// Predicts the semantic grid of the mapper's last scan, reading its layers in place: `classes`
/// (`classes_len` bytes, at least `GRIDCORE_CELLS`) gets one class id (0-11) per cell,
/// row-major, the argmax of the 12 logits (ties to the lower id); `probabilities`, if not NULL
/// (`probabilities_len` floats, at least `12 * GRIDCORE_CELLS`), gets the per-class
/// probabilities (softmax), 12 planes of `GRIDCORE_CELLS` in class order. Allocates no buffer
/// of grid size once warm.
///
/// # Safety
/// `classes` writable for `classes_len` bytes; `probabilities` NULL or writable for
/// `probabilities_len` floats.
#[no_mangle]
pub unsafe extern "C" fn gridcore_segmenter_segment(
    segmenter: *mut gridcore_segmenter,
    mapper: *const gridcore_mapper,
    classes: *mut u8,
    classes_len: usize,
    probabilities: *mut f32,
    probabilities_len: usize,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(segmenter, mapper, classes);
        let seg = live!(SEGMENTERS, segmenter);
        let mapper = live!(MAPPERS, mapper);
        // SAFETY: the caller's promise on the buffers.
        let (classes, probabilities) =
            match unsafe { outputs(1, classes, classes_len, probabilities, probabilities_len) } {
                Ok(o) => o,
                Err(s) => return s,
            };
        // The only place that holds two locks: mapper, then segmenter.
        let m = lock(&mapper);
        let layers = m.mapper.layers();
        let result =
            lock(&seg).segment_batch(std::slice::from_ref(&layers), classes, probabilities);
        result.map_or_else(failed, |()| gridcore_status::Ok)
    })
}

/// As `gridcore_segmenter_segment`, for `batch` scans whose layers the caller holds: `layers`
/// (`layers_len` floats, at least `batch * GRIDCORE_LAYERS * GRIDCORE_CELLS`) holds each scan's
/// five layers as `gridcore_mapper_layers` writes them, scan after scan; scan `i`'s classes go
/// to `classes + i * GRIDCORE_CELLS`, its probabilities to
/// `probabilities + i * 12 * GRIDCORE_CELLS`. One model run for the whole batch. `batch = 0`
/// does nothing.
///
/// # Safety
/// `layers` readable for `layers_len` floats; the outputs as in `gridcore_segmenter_segment`.
#[no_mangle]
pub unsafe extern "C" fn gridcore_segmenter_segment_layers(
    segmenter: *mut gridcore_segmenter,
    layers: *const f32,
    layers_len: usize,
    batch: usize,
    classes: *mut u8,
    classes_len: usize,
    probabilities: *mut f32,
    probabilities_len: usize,
) -> gridcore_status {
    ffi_boundary!({
        non_null!(segmenter, layers, classes);
        let seg = live!(SEGMENTERS, segmenter);
        let Some(need) = batch
            .checked_mul(LAYERS_LEN)
            .filter(|n| n.checked_mul(4).is_some_and(|b| b <= isize::MAX as usize))
        else {
            return gridcore_status::SizeOverflow;
        };
        if layers_len < need {
            return gridcore_status::BufferTooSmall;
        }
        // SAFETY: the caller's promise on the buffers.
        let (classes, probabilities) = match unsafe {
            outputs(
                batch,
                classes,
                classes_len,
                probabilities,
                probabilities_len,
            )
        } {
            Ok(o) => o,
            Err(s) => return s,
        };
        // SAFETY: the caller promises layers_len >= need readable floats.
        let values = unsafe { std::slice::from_raw_parts(layers, need) };
        let views: Result<Vec<_>, _> = values
            .chunks_exact(LAYERS_LEN)
            .map(gridcore::GridLayers::new)
            .collect();
        let views = match views {
            Ok(v) => v,
            Err(e) => return e.into(),
        };
        let result = lock(&seg).segment_batch(&views, classes, probabilities);
        result.map_or_else(failed, |()| gridcore_status::Ok)
    })
}
