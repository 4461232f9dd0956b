//! The panic boundary every exported function goes through, its NULL checks, and locks that a
//! caught panic cannot poison.

use std::sync::{Mutex, MutexGuard};

/// Runs `body`, turning a panic into `GRIDCORE_STATUS_PANIC`: the one panic boundary of every
/// exported function.
macro_rules! ffi_boundary {
    ($body:block) => {
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(
            || -> $crate::gridcore_status { $body },
        )) {
            Ok(status) => status,
            Err(_) => $crate::gridcore_status::Panic,
        }
    };
}

/// Returns early with `NullParameter` when any pointer is NULL.
macro_rules! non_null {
    ($($p:expr),+) => {
        if false $(|| $p.is_null())+ {
            return $crate::gridcore_status::NullParameter;
        }
    };
}

/// Takes a lock whether or not a panic poisoned it: every object behind one is left in a sound
/// state by the code that holds it (a panic there is reported as `GRIDCORE_STATUS_PANIC`).
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}
