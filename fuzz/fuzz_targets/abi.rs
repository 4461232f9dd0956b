//! The C ABI with arbitrary arguments over valid memory: every call returns a status (never a
//! crash or a panic escaping), and what the status promises holds. Covers both modes (polar
//! through a shared table), `_compute_parallel` (the same statistics, and now and then the same
//! layers, as one thread), `_layer`, `_layers`, `_layer_view`, `_stats`, the label encoder,
//! status messages and handle lifetimes. The handles and output buffers are made once and
//! reused by every input. What touches whole grids (a scan, 2-10 MB copies, encoding 500 k
//! cells) runs now and then (`now_and_then!` in `common.rs`), so that most inputs exercise the
//! argument checks at full speed; new handles (14 MB each) are rarer still.
#![no_main]

#[macro_use]
#[path = "common.rs"]
mod common;

use arbitrary::Arbitrary;
use gridffi::*;
use libfuzzer_sys::fuzz_target;
use std::sync::{Mutex, OnceLock};

/// One fuzz case; its `Debug` output is the reproducer.
#[derive(Arbitrary, Debug)]
struct Case {
    /// Picks each output length from the values around its limit (see `length`).
    out_len: u8,
    grid_len: u8,
    count: u16,
    stride: u8,
    offsets: [u8; 4],
    data: Vec<u8>,
    labels: Vec<u32>,
    layer: u32,
    status: u32,
    message_len: u8,
    new_mode: u32,
    height_offset: f32,
    threads: u8,
}

struct Fixture {
    exact: *mut gridcore_mapper,
    polar: *mut gridcore_mapper,
    encoder: *mut gridcore_encoder,
    /// A handle freed at set-up: must stay invalid for every call.
    stale: *mut gridcore_mapper,
    out: Vec<f32>,
    grid: Vec<u8>,
}
// SAFETY: the handles are tokens the library checks; the fixture is used under the mutex.
unsafe impl Send for Fixture {}

fn fixture() -> &'static Mutex<Fixture> {
    static F: OnceLock<Mutex<Fixture>> = OnceLock::new();
    F.get_or_init(|| {
        let (mut exact, mut polar, mut encoder, mut stale) = (
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
        );
        let mut table = std::ptr::null_mut();
        // SAFETY: every output is writable.
        unsafe {
            assert_eq!(
                gridcore_mapper_new(GRIDCORE_MODE_EXACT, 0.0, &mut exact),
                gridcore_status::Ok
            );
            assert_eq!(gridcore_polar_table_new(&mut table), gridcore_status::Ok);
            assert_eq!(
                gridcore_mapper_new_polar(table, 1.73, &mut polar),
                gridcore_status::Ok
            );
            assert_eq!(gridcore_encoder_new(&mut encoder), gridcore_status::Ok);
            assert_eq!(
                gridcore_mapper_new(GRIDCORE_MODE_EXACT, 0.0, &mut stale),
                gridcore_status::Ok
            );
        }
        gridcore_polar_table_free(table);
        gridcore_mapper_free(stale);
        Mutex::new(Fixture {
            exact,
            polar,
            encoder,
            stale,
            out: vec![0.0; 6 * GRIDCORE_CELLS],
            grid: vec![0; GRIDCORE_CELLS + 64],
        })
    })
}

/// An output length from a selector: with `grids`, the `small` limit, just above it or the
/// `large` one; else one short of `small` or far below it (the length checks).
fn length(selector: u8, grids: bool, small: usize, large: usize) -> usize {
    match (grids, selector % 4) {
        (true, 0) => large,
        (true, k) => small + usize::from(k - 1),
        (false, 0 | 1) => small - 1,
        (false, _) => usize::from(selector),
    }
}

fuzz_target!(|c: Case| {
    let mut f = fixture().lock().unwrap();
    let f = &mut *f;
    // Whole-grid work on this input: a scan (polar even more rarely), outputs long enough.
    let grids = now_and_then!(16);
    let m = if grids && now_and_then!(16) {
        f.polar
    } else {
        f.exact
    };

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
    let layout_ok = stride >= 4 && used <= stride;
    let mut stats = gridcore_stats::default();
    // SAFETY: `count` records of `stride` bytes fit in `data` (checked above).
    let s = unsafe {
        gridcore_mapper_compute(m, c.data.as_ptr(), count, stride, x, y, z, i, &mut stats)
    };
    match s {
        gridcore_status::Ok => {
            assert!(layout_ok);
            assert_eq!(
                stats.used + stats.outside_grid + stats.skipped_non_finite,
                count
            );
            let mut again = gridcore_stats::default();
            // SAFETY: again is writable.
            assert_eq!(
                unsafe { gridcore_mapper_stats(m, &mut again) },
                gridcore_status::Ok
            );
            assert_eq!(again.used, stats.used);
        }
        gridcore_status::InvalidArgument => assert!(!layout_ok || !grids),
        other => panic!("compute returned {other:?}"),
    }

    // The same scan in parts (threads are started per phase, so now and then): the same
    // statistics; with `grids`, the same layers too.
    if now_and_then!(64) {
        // 0 and 17 are refused; 1-6 keep the parts' planes (4-4.6 MB each, cleared per call)
        // small enough for the fuzzer's pace.
        let threads = match c.threads % 8 {
            7 => 17,
            k => u32::from(k),
        };
        let valid = (1..=16).contains(&threads);
        let whole = GRIDCORE_LAYERS as usize * GRIDCORE_CELLS;
        let mut n = 0usize;
        if grids && s == gridcore_status::Ok {
            // SAFETY: out holds 6 grids of floats.
            let c1 = unsafe { gridcore_mapper_layers(m, f.out.as_mut_ptr(), whole, &mut n) };
            assert_eq!(c1, gridcore_status::Ok);
        }
        let mut split = gridcore_stats::default();
        // SAFETY: as for `_compute` above; split is writable.
        let p = unsafe {
            gridcore_mapper_compute_parallel(
                m,
                c.data.as_ptr(),
                count,
                stride,
                x,
                y,
                z,
                i,
                threads,
                &mut split,
            )
        };
        match p {
            gridcore_status::Ok => {
                assert!(valid && layout_ok);
                if s == gridcore_status::Ok {
                    assert_eq!(
                        (split.used, split.outside_grid, split.skipped_non_finite),
                        (stats.used, stats.outside_grid, stats.skipped_non_finite)
                    );
                }
                if grids && s == gridcore_status::Ok {
                    let (first, second) = f.out.split_at_mut(whole);
                    let second = &mut second[..GRIDCORE_CELLS];
                    // One layer at a time into the spare grid, compared as bytes.
                    for layer in 0..GRIDCORE_LAYERS {
                        // SAFETY: second holds one grid of floats.
                        let r = unsafe {
                            gridcore_mapper_layer(
                                m,
                                layer,
                                second.as_mut_ptr(),
                                GRIDCORE_CELLS,
                                &mut n,
                            )
                        };
                        assert_eq!(r, gridcore_status::Ok);
                        let start = layer as usize * GRIDCORE_CELLS;
                        let want = &first[start..start + GRIDCORE_CELLS];
                        let bytes = |v: &[f32]| {
                            v.iter()
                                .flat_map(|x| x.to_bits().to_ne_bytes())
                                .collect::<Vec<u8>>()
                        };
                        assert!(
                            bytes(want) == bytes(second),
                            "layer {layer} differs in parts"
                        );
                    }
                }
            }
            gridcore_status::InvalidArgument => assert!(!valid || !layout_ok),
            other => panic!("compute_parallel returned {other:?}"),
        }
    }

    // One layer, all layers and a view, each into buffers of arbitrary length.
    let len = length(
        c.out_len,
        grids,
        GRIDCORE_CELLS,
        GRIDCORE_LAYERS as usize * GRIDCORE_CELLS,
    );
    let mut n = 0usize;
    // SAFETY: out holds at least len floats.
    let s = unsafe { gridcore_mapper_layer(m, c.layer, f.out.as_mut_ptr(), len, &mut n) };
    match s {
        gridcore_status::Ok => {
            assert!(c.layer < GRIDCORE_LAYERS && n == GRIDCORE_CELLS && len >= GRIDCORE_CELLS)
        }
        gridcore_status::InvalidArgument => assert!(c.layer >= GRIDCORE_LAYERS),
        gridcore_status::BufferTooSmall => assert!(len < GRIDCORE_CELLS),
        other => panic!("layer returned {other:?}"),
    }
    let (mut view, mut view_len) = (std::ptr::null(), 0usize);
    // SAFETY: both outputs are writable.
    let v = unsafe { gridcore_mapper_layer_view(m, c.layer, &mut view, &mut view_len) };
    assert_eq!(v == gridcore_status::Ok, c.layer < GRIDCORE_LAYERS);
    if s == gridcore_status::Ok && v == gridcore_status::Ok {
        assert_eq!(view_len, GRIDCORE_CELLS);
        // Compared as bytes (one memcmp, not 500 k traced comparisons): bit-equal, NaN too.
        // SAFETY: the view holds view_len floats until the next compute on m, and out at
        // least as many; any f32 is 4 plain bytes.
        let (view, copy) = unsafe {
            (
                std::slice::from_raw_parts(view.cast::<u8>(), 4 * view_len),
                std::slice::from_raw_parts(f.out.as_ptr().cast::<u8>(), 4 * view_len),
            )
        };
        assert!(view == copy, "layer view differs from the layer copy");
    }
    // SAFETY: out holds at least len floats.
    let s = unsafe { gridcore_mapper_layers(m, f.out.as_mut_ptr(), len, &mut n) };
    let all = GRIDCORE_LAYERS as usize * GRIDCORE_CELLS;
    match s {
        gridcore_status::Ok => assert!(len >= all && n == all),
        gridcore_status::BufferTooSmall => assert!(len < all),
        other => panic!("layers returned {other:?}"),
    }

    // The label encoder on the same points, with as many labels as there are (or fewer).
    // Encoding a whole grid reads 6 M class counts (under the sanitizers and the fuzzer's
    // comparison tracing, most of an input's time): rarer still than the other grid work.
    let encode_grid = grids && now_and_then!(8);
    let grid_len = length(c.grid_len, encode_grid, GRIDCORE_CELLS, f.grid.len());
    let labels = if c.labels.len() >= count {
        c.labels.as_ptr()
    } else {
        std::ptr::null()
    };
    let mut labelled = 0usize;
    // SAFETY: points as above; labels holds count values when not NULL; grid holds grid_len.
    let s = unsafe {
        gridcore_encoder_encode(
            f.encoder,
            c.data.as_ptr(),
            count,
            stride,
            x,
            y,
            z,
            i,
            labels,
            f.grid.as_mut_ptr(),
            grid_len,
            &mut labelled,
        )
    };
    match s {
        gridcore_status::Ok => {
            assert!(layout_ok && grid_len >= GRIDCORE_CELLS && (count == 0 || !labels.is_null()));
            let counted = f.grid[..GRIDCORE_CELLS]
                .iter()
                .filter(|&&g| g != GRIDCORE_UNLABELED)
                .count();
            assert_eq!(counted, labelled);
            assert!(labelled <= count);
        }
        gridcore_status::NullParameter => assert!(count > 0 && labels.is_null()),
        gridcore_status::BufferTooSmall => assert!(grid_len < GRIDCORE_CELLS),
        gridcore_status::InvalidArgument => assert!(!layout_ok),
        other => panic!("encode returned {other:?}"),
    }

    let mut msg = [0 as std::ffi::c_char; 256];
    let msg_len = usize::from(c.message_len);
    // SAFETY: msg holds at least message_len bytes.
    let _ = unsafe { gridcore_status_message(c.status, msg.as_mut_ptr(), msg_len, &mut n) };
    assert!(msg_len == 0 || (n < msg_len && msg[n] == 0));

    // The stale handle stays stale whatever was made since.
    // SAFETY: stats is writable; a stale handle is never dereferenced.
    assert_eq!(
        unsafe { gridcore_mapper_stats(f.stale, &mut stats) },
        gridcore_status::InvalidHandle
    );

    // A handle's life, now and then: bad modes refused, freed handles detected.
    if now_and_then!(256) {
        let mut h = std::ptr::null_mut();
        // Exact, or an unknown mode (polar builds a table: too slow for a fuzz case).
        let mode = if c.new_mode % 2 == 1 {
            c.new_mode | 2
        } else {
            GRIDCORE_MODE_EXACT
        };
        // SAFETY: h is writable.
        let s = unsafe { gridcore_mapper_new(mode, c.height_offset, &mut h) };
        if s == gridcore_status::Ok {
            gridcore_mapper_free(h);
            // SAFETY: freed handles are detected without being dereferenced.
            assert_eq!(
                unsafe { gridcore_mapper_stats(h, &mut stats) },
                gridcore_status::InvalidHandle
            );
            gridcore_mapper_free(h);
        } else {
            assert!(mode != GRIDCORE_MODE_EXACT || !c.height_offset.is_finite());
        }
    }
});
