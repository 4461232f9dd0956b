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

// The macros first: the modules after them use them.
#[macro_use]
mod boundary;
#[macro_use]
mod handles;
mod points;
#[cfg(test)]
mod tests;
mod threads;

// The exported objects, in the header's order (cbindgen writes the functions in the order it
// reads them): status, mapper, polar table, a mapper's per-scan calls, encoder, segmenter.
mod status;

mod mapper;

mod polar_table;

mod compute;

mod encoder;

#[cfg(feature = "infer")]
mod segmenter;

pub use compute::*;
pub use encoder::*;
pub use mapper::*;
pub use polar_table::*;
#[cfg(feature = "infer")]
pub use segmenter::*;
pub use status::*;
