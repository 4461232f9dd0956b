//! The crate's one error type: small, `Copy`, no strings.

use core::fmt;

/// What went wrong when checking caller-provided input or storage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Error {
    /// A caller-provided buffer is shorter than the length the operation needs.
    BufferTooShort,
    /// A point stride is zero or too small to hold the fields it must hold.
    StrideTooSmall,
    /// A field offset plus its 4 bytes reaches past the end of the point stride.
    FieldOutsideStride,
    /// A raw point buffer's length is not a whole number of points.
    PartialPoint,
    /// A configuration value is out of its documented range.
    InvalidConfig,
    /// The polar lookup table was built for another polar configuration.
    LutMismatch,
    /// Two inputs that must have the same length do not (points and labels, ground truth and
    /// prediction).
    LengthMismatch,
    /// The allocator could not provide the storage (feature `alloc` only).
    OutOfMemory,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Error::BufferTooShort => "buffer shorter than required",
            Error::StrideTooSmall => "point stride too small for its fields",
            Error::FieldOutsideStride => "field offset outside the point stride",
            Error::PartialPoint => "buffer length is not a whole number of points",
            Error::InvalidConfig => "configuration value out of range",
            Error::LutMismatch => "polar lookup table built for another configuration",
            Error::LengthMismatch => "inputs differ in length",
            Error::OutOfMemory => "not enough memory for the storage",
        })
    }
}

impl core::error::Error for Error {}
