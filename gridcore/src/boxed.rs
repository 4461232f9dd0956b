//! Heap-backed constructors (feature `alloc`): the same checked storage as the caller-provided
//! kind, taken from the allocator with `try_reserve`, so that a failed allocation is an
//! [`Error::OutOfMemory`] instead of an abort of the host process.

use crate::encode::{ClassCounts, CLASS_COUNTS_LEN};
use crate::layers::LAYERS_LEN;
use crate::mapper::{GridMapper, MapperConfig, SCRATCH_LEN};
use crate::polar::{PolarConfig, PolarGrid, PolarLut};
use crate::Error;
use alloc::boxed::Box;
use alloc::vec::Vec;

/// `len` copies of `value` on the heap, or [`Error::OutOfMemory`].
fn filled<T: Clone>(len: usize, value: T) -> Result<Box<[T]>, Error> {
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| Error::OutOfMemory)?;
    v.resize(len, value);
    Ok(v.into_boxed_slice())
}

impl GridMapper<Box<[f32]>, Box<[u32]>> {
    /// A mapper with heap storage (14 MB); see [`GridMapper::new`].
    pub fn new_boxed(config: MapperConfig) -> Result<Self, Error> {
        if !config.height_offset_m.is_finite() {
            return Err(Error::InvalidConfig);
        }
        Self::new(filled(LAYERS_LEN, 0.0)?, filled(SCRATCH_LEN, 0)?, config)
    }
}

impl PolarLut<Box<[u32]>> {
    /// Builds the table for `config` on the heap (about 0.5 s in a release build). The default
    /// configuration samples its cells once; any other samples twice, once to size the storage
    /// ([`PolarLut::required_len`]).
    pub fn new_boxed(config: PolarConfig) -> Result<Self, Error> {
        let len = Self::required_len(config)?;
        Self::build(filled(len, 0)?, config)
    }
}

impl PolarGrid<Box<[f32]>> {
    /// A polar grid with heap storage for `config`; see [`PolarGrid::new`].
    pub fn new_boxed(config: PolarConfig) -> Result<Self, Error> {
        let len = Self::required_len(config)?;
        Self::new(filled(len, 0.0)?, config)
    }
}

impl ClassCounts<Box<[u16]>> {
    /// Class counts with heap storage (12 MB); see [`ClassCounts::new`].
    pub fn new_boxed() -> Result<Self, Error> {
        Self::new(filled(CLASS_COUNTS_LEN, 0)?)
    }
}
