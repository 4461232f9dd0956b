//! The polar lookup table handle, shared read-only by polar mappers.

use crate::gridcore_status;
use crate::handles::Registry;
use gridcore::PolarConfig;

/// The polar lookup table (7.2 MB, about half a second to build), shareable read-only by any
/// number of polar mappers, also across threads. Opaque handle.
pub struct gridcore_polar_table {
    _opaque: [u8; 0],
}

/// The live tables.
pub(crate) static TABLES: Registry<gridcore::PolarLut<Box<[u32]>>> = Registry::new();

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
        match gridcore::PolarLut::new_boxed(PolarConfig::default()) {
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
