//! The mapper handle: a grid map's storage reused scan after scan, its computation (on one
//! thread or several) and its layers.

use crate::handles::Registry;
use crate::polar_table::{gridcore_polar_table, TABLES};
use crate::{gridcore_status, GRIDCORE_MODE_EXACT, GRIDCORE_MODE_POLAR};
use gridcore::{MapperConfig, Mode, OwnedMapper, PolarConfig, SharedLut};
use std::sync::Mutex;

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

/// What a mapper handle stands for: gridcore's owned mapper and the last scan's statistics.
pub(crate) struct MapperState {
    pub(crate) mapper: OwnedMapper,
    pub(crate) last: gridcore_stats,
}

pub(crate) static MAPPERS: Registry<Mutex<MapperState>> = Registry::new();

/// A mapper whose stored heights get `height_offset_m` added, with the given polar table or
/// none (exact mode).
fn new_mapper(
    height_offset_m: f32,
    table: Option<SharedLut>,
    out: *mut *mut gridcore_mapper,
) -> gridcore_status {
    let config = MapperConfig::default().with_height_offset(height_offset_m);
    let mapper = match table {
        Some(lut) => OwnedMapper::with_lut(config, lut),
        None => OwnedMapper::new(Mode::Exact, config),
    };
    let mapper = match mapper {
        Ok(m) => m,
        Err(e) => return e.into(),
    };
    let handle = MAPPERS.insert(Mutex::new(MapperState {
        mapper,
        last: gridcore_stats::default(),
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
            match gridcore::shared_lut(PolarConfig::default()) {
                Ok(lut) => Some(lut),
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
