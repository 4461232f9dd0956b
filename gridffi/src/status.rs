//! Status codes (never renumbered) and their messages, and the library version.

use std::ffi::c_char;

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
    /// The model breaks the model contract, versions 1 and 2 (segmenter; detail as above).
    Contract = 9,
    /// ONNX Runtime could not be found (`ORT_DYLIB_PATH`) or loaded, or is older than 1.31
    /// (segmenter; detail as above).
    Runtime = 10,
    /// The execution provider asked for is not in this build or this ONNX Runtime, and
    /// `GRIDCORE_SEGMENTER_REQUIRE_GPU` forbids the CPU fallback (segmenter; detail as above).
    Provider = 11,
    /// ONNX Runtime failed while running the model (segmenter; detail as above).
    Inference = 12,
}

impl gridcore_status {
    pub(crate) const ALL: [gridcore_status; 13] = [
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

    pub(crate) fn message(self) -> &'static str {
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
            gridcore_status::Contract => "the model breaks the model contract (versions 1 and 2)",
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
pub(crate) unsafe fn write_message(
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
