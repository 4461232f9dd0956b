//! What one scan allocates once the segmenter is warm, counted by a global allocator: no
//! buffer of grid size (the input, output and argmax scratch are made once), and how many
//! small allocations ort still makes per run; the same for a batch with probabilities. Both
//! contract versions; and a contract-v2 segmenter never makes a buffer the size of the layers
//! for one scan (it feeds the caller's layers in place), where a v1 one must (its normalised
//! input).

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;

static ON: AtomicBool = AtomicBool::new(false);
static COUNT: AtomicUsize = AtomicUsize::new(0);
static LARGEST: AtomicUsize = AtomicUsize::new(0);
static BYTES: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ON.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
            BYTES.fetch_add(layout.size(), Ordering::Relaxed);
            LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        }
        // SAFETY: the caller's layout, passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: ptr came from System.alloc with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn reset() {
    for c in [&COUNT, &LARGEST, &BYTES] {
        c.store(0, Ordering::Relaxed);
    }
}

#[test]
fn a_warm_segmenter_allocates_no_grid_sized_buffer_per_scan() {
    for (file, version) in [("fixture-m3l-ido.onnx", 1), ("fixture-m3l-ido-v2.onnx", 2)] {
        per_scan(file, version);
    }
}

fn per_scan(file: &str, version: u32) {
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(file);
    let options = common::options().with_intra_threads(1);
    let values = vec![1.0f32; gridcore::LAYERS_LEN];
    let layers = gridcore::GridLayers::new(&values).unwrap();
    let mut out = vec![0u8; gridcore::CELLS];
    // The segmenter made and its first scan: a v1 model's normalised input is a buffer of the
    // layers' size; a v2 model is fed the layers themselves.
    reset();
    ON.store(true, Ordering::Relaxed);
    let mut seg = gridinfer::Segmenter::try_new(&model, options).unwrap();
    assert_eq!(seg.contract().version, version);
    seg.segment(&layers, &mut out).unwrap();
    ON.store(false, Ordering::Relaxed);
    let largest = LARGEST.load(Ordering::Relaxed);
    eprintln!("{file}: the largest allocation while made and on its first scan: {largest} bytes");
    let layers_bytes = gridcore::LAYERS_LEN * 4;
    if version == 1 {
        assert!(
            largest >= layers_bytes,
            "{file}: no input buffer ({largest} bytes)"
        );
    } else {
        assert!(
            largest < layers_bytes,
            "{file}: a {largest}-byte buffer for one scan"
        );
    }
    reset();
    ON.store(true, Ordering::Relaxed);
    for _ in 0..3 {
        seg.segment(&layers, &mut out).unwrap();
    }
    ON.store(false, Ordering::Relaxed);
    let (n, bytes, largest) = (
        COUNT.load(Ordering::Relaxed) / 3,
        BYTES.load(Ordering::Relaxed) / 3,
        LARGEST.load(Ordering::Relaxed),
    );
    eprintln!("{file}: per scan: {n} Rust allocations, {bytes} bytes, the largest {largest} bytes");
    // A grid plane is 2 MB (f32) or 0.5 MB (u8): nothing near that may be allocated per scan.
    assert!(largest < 64 * 1024, "a {largest}-byte allocation per scan");

    // A batch of two with probabilities: its tensors are made on the first call of that batch
    // size, then reused.
    let batch = [layers, layers];
    let mut classes = vec![0u8; 2 * gridcore::CELLS];
    let mut probs = vec![0f32; 2 * gridcore::CLASSES * gridcore::CELLS];
    seg.segment_batch(&batch, &mut classes, Some(&mut probs))
        .unwrap(); // warm-up of batch size 2
    LARGEST.store(0, Ordering::Relaxed);
    ON.store(true, Ordering::Relaxed);
    for _ in 0..2 {
        seg.segment_batch(&batch, &mut classes, Some(&mut probs))
            .unwrap();
    }
    ON.store(false, Ordering::Relaxed);
    let largest = LARGEST.load(Ordering::Relaxed);
    eprintln!("{file}: per batch of 2 with probabilities: the largest allocation {largest} bytes");
    assert!(largest < 64 * 1024, "a {largest}-byte allocation per batch");
}
