//! Handles as tokens: each `_new` hands out a number never handed out before in the process,
//! and a registry per kind maps live tokens to their objects.

use crate::boundary::lock;
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};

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
pub(crate) struct Registry<T>(OnceLock<Mutex<HashMap<usize, Arc<T>>>>);

impl<T> Registry<T> {
    pub(crate) const fn new() -> Self {
        Self(OnceLock::new())
    }

    fn table(&self) -> MutexGuard<'_, HashMap<usize, Arc<T>>> {
        lock(self.0.get_or_init(|| Mutex::new(HashMap::new())))
    }

    /// Stores `value` and returns its token as the handle pointer `H`. The pointer is a number
    /// only: the library never dereferences a handle.
    pub(crate) fn insert<H>(&self, value: T) -> *mut H {
        let token = next_token();
        self.table().insert(token, Arc::new(value));
        std::ptr::without_provenance_mut(token)
    }

    pub(crate) fn get<H>(&self, handle: *const H) -> Option<Arc<T>> {
        self.table().get(&handle.addr()).cloned()
    }

    pub(crate) fn remove<H>(&self, handle: *const H) -> Option<Arc<T>> {
        self.table().remove(&handle.addr())
    }
}

/// Returns early with `InvalidHandle` unless `$h` is a live handle of `$registry`; else the
/// object.
macro_rules! live {
    ($registry:expr, $h:expr) => {
        match $registry.get($h) {
            Some(object) => object,
            None => return $crate::gridcore_status::InvalidHandle,
        }
    };
}
