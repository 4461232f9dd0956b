//! The C ABI with arbitrary arguments over valid memory: every call returns a status (never a
//! crash or a panic escaping), and what the status promises holds.
#![no_main]

use arbitrary::Arbitrary;
use gridffi::*;
use libfuzzer_sys::fuzz_target;
use std::sync::{Mutex, OnceLock};

/// One fuzz case; its `Debug` output is the reproducer.
#[derive(Arbitrary, Debug)]
struct Case {
    new_mode: u32,
    height_offset: f32,
    count: u16,
    stride: u8,
    offsets: [u8; 4],
    data: Vec<u8>,
    layer: u32,
    out_len: u32,
    status: u32,
    message_len: u8,
    free_first: bool,
}

struct Mapper(*mut gridcore_mapper);
// SAFETY: the mapper is only used under the mutex below.
unsafe impl Send for Mapper {}

fuzz_target!(|c: Case| {
    static MAPPER: OnceLock<Mutex<Mapper>> = OnceLock::new();
    let shared = MAPPER.get_or_init(|| {
        let mut m = std::ptr::null_mut();
        // SAFETY: m is writable.
        assert_eq!(
            unsafe { gridcore_mapper_new(GRIDCORE_MODE_EXACT, 0.0, &mut m) },
            gridcore_status::Ok
        );
        Mutex::new(Mapper(m))
    });
    let m = shared.lock().unwrap();

    // Only pass as many records as `data` really holds: the ABI cannot check memory it is given.
    let stride = usize::from(c.stride);
    let used = c
        .offsets
        .iter()
        .map(|&o| usize::from(o) + 4)
        .max()
        .unwrap_or(4);
    let fits = |n: usize| n == 0 || (n - 1) * stride + used <= c.data.len();
    let count = if fits(usize::from(c.count)) {
        usize::from(c.count)
    } else {
        0
    };
    let [x, y, z, i] = c.offsets.map(usize::from);
    let mut stats = gridcore_stats::default();
    // SAFETY: `count` records of `stride` bytes fit in `data` (checked above).
    let s = unsafe {
        gridcore_mapper_compute(m.0, c.data.as_ptr(), count, stride, x, y, z, i, &mut stats)
    };
    match s {
        gridcore_status::Ok => assert_eq!(
            stats.used + stats.outside_grid + stats.skipped_non_finite,
            count
        ),
        gridcore_status::InvalidArgument => {}
        other => panic!("compute returned {other:?}"),
    }

    let len = (c.out_len as usize) % (6 * GRIDCORE_CELLS);
    let mut out = vec![0.0f32; len];
    let mut n = 0usize;
    // SAFETY: out holds len floats.
    let s = unsafe { gridcore_mapper_layer(m.0, c.layer, out.as_mut_ptr(), len, &mut n) };
    assert!(matches!(
        s,
        gridcore_status::Ok | gridcore_status::InvalidArgument | gridcore_status::BufferTooSmall
    ));
    if s == gridcore_status::Ok {
        assert!(c.layer < GRIDCORE_LAYERS && n == GRIDCORE_CELLS && len >= GRIDCORE_CELLS);
    }

    let mut msg = vec![0 as std::ffi::c_char; usize::from(c.message_len)];
    // SAFETY: msg holds message_len bytes.
    let _ = unsafe { gridcore_status_message(c.status, msg.as_mut_ptr(), msg.len(), &mut n) };
    assert!(msg.is_empty() || n < msg.len());

    // A handle's life: bad modes refused, freed handles detected.
    let mut h = std::ptr::null_mut();
    // Exact, or an unknown mode (polar would build a lookup table per case: too slow here).
    let mode = if c.new_mode % 2 == 1 {
        c.new_mode | 2
    } else {
        GRIDCORE_MODE_EXACT
    };
    // SAFETY: h is writable.
    let s = unsafe { gridcore_mapper_new(mode, c.height_offset, &mut h) };
    if s == gridcore_status::Ok {
        if c.free_first {
            // SAFETY: h is a live handle, used by this thread only.
            unsafe { gridcore_mapper_free(h) };
            // SAFETY: freed handles are detected without being dereferenced.
            assert_eq!(
                unsafe { gridcore_mapper_stats(h, &mut stats) },
                gridcore_status::InvalidHandle
            );
        }
        // SAFETY: a live handle is freed, a freed one ignored.
        unsafe { gridcore_mapper_free(h) };
    } else {
        assert!(mode != GRIDCORE_MODE_EXACT || !c.height_offset.is_finite());
    }
});
