//! The mapper on arbitrary strided layouts, counts and buffers (as a C caller might pass
//! them), in both modes: `StridedPoints::new` refuses what does not fit, and what it accepts
//! maps without panicking, the stats accounting for every point. Storage is made once; the
//! polar mode (its remap costs a few milliseconds) and a new height offset (14 MB to
//! re-initialise) run now and then (`now_and_then!` in `common.rs`).
#![no_main]

#[macro_use]
#[path = "common.rs"]
mod common;

use arbitrary::Arbitrary;
use gridcore::{
    GridMapper, MapperConfig, PointLayout, PolarConfig, PolarGrid, PolarLut, StridedPoints,
    LAYERS_LEN, SCRATCH_LEN,
};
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

struct Bufs {
    /// `None` only while its storage moves to a mapper with a new height offset.
    mapper: Option<GridMapper<Vec<f32>, Vec<u32>>>,
    lut: PolarLut<Box<[u32]>>,
    grid: PolarGrid<Box<[f32]>>,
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
    static BUFS: OnceLock<Mutex<Bufs>> = OnceLock::new();
    let mut bufs = BUFS
        .get_or_init(|| {
            Mutex::new(Bufs {
                mapper: Some(
                    GridMapper::new(
                        vec![0.0; LAYERS_LEN],
                        vec![0; SCRATCH_LEN],
                        MapperConfig::default(),
                    )
                    .unwrap(),
                ),
                lut: PolarLut::new_boxed(PolarConfig::default()).unwrap(),
                grid: PolarGrid::new_boxed(PolarConfig::default()).unwrap(),
            })
        })
        .lock()
        .unwrap();
    let Bufs { mapper, lut, grid } = &mut *bufs;
    // A new height offset re-initialises the 14 MB of storage, now and then (the mapper then
    // keeps that offset for the inputs after it).
    if now_and_then!(128) {
        let config = MapperConfig::default().with_height_offset(case.height_offset);
        if !case.height_offset.is_finite() {
            let refused = GridMapper::new(Vec::<f32>::new(), Vec::<u32>::new(), config);
            assert_eq!(refused.err(), Some(gridcore::Error::InvalidConfig));
            return;
        }
        let (layers, scratch) = mapper.take().unwrap().into_parts();
        *mapper = Some(GridMapper::new(layers, scratch, config).unwrap());
    }
    let mapper = mapper.as_mut().unwrap();
    let s = if now_and_then!(64) {
        mapper.compute_polar(&points, lut, grid).unwrap()
    } else {
        mapper.compute_exact(&points).unwrap()
    };
    assert_eq!(s.used + s.outside_grid + s.skipped_non_finite, points.len());
});
