//! The mapper on arbitrary strided layouts, counts and buffers (as a C caller might pass
//! them): `StridedPoints::new` refuses what does not fit, and what it accepts maps without
//! panicking.
#![no_main]

use arbitrary::Arbitrary;
use gridcore::{GridMapper, MapperConfig, PointLayout, StridedPoints, LAYERS_LEN, SCRATCH_LEN};
use libfuzzer_sys::fuzz_target;
use std::sync::{Mutex, OnceLock};

/// One fuzz case; its `Debug` output is the reproducer `cargo fuzz fmt` prints.
#[derive(Arbitrary, Debug)]
struct Case {
    stride: u8,
    x: u8,
    y: u8,
    z: u8,
    intensity: u8,
    count: u16,
    height_offset: f32,
    data: Vec<u8>,
}

fuzz_target!(|case: Case| {
    let layout = PointLayout {
        stride: usize::from(case.stride),
        x: usize::from(case.x),
        y: usize::from(case.y),
        z: usize::from(case.z),
        intensity: usize::from(case.intensity),
    };
    let Ok(points) = StridedPoints::new(&case.data, usize::from(case.count), layout) else {
        return;
    };
    static SCRATCH: OnceLock<Mutex<(Vec<f32>, Vec<u32>)>> = OnceLock::new();
    let mut bufs = SCRATCH
        .get_or_init(|| Mutex::new((vec![0.0; LAYERS_LEN], vec![0; SCRATCH_LEN])))
        .lock()
        .unwrap();
    let (layers, scratch) = &mut *bufs;
    let config = MapperConfig::default().with_height_offset(case.height_offset);
    let Ok(mut mapper) = GridMapper::new(&mut layers[..], &mut scratch[..], config) else {
        assert!(!case.height_offset.is_finite());
        return;
    };
    let s = mapper.compute_exact(&points);
    assert_eq!(s.used + s.outside_grid + s.skipped_non_finite, points.len());
});
