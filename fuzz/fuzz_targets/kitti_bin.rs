//! The KITTI `.bin` reader and both mapper modes on arbitrary bytes: either an error or a map,
//! never a panic, and the stats always account for every point. The storage is made once and
//! reused; the polar mode (a few milliseconds per scan for its remap of every cell) runs now and
//! then (`now_and_then!` in `common.rs`), the exact mode on every input.
#![no_main]

#[macro_use]
#[path = "common.rs"]
mod common;

use gridcore::{GridMapper, MapperConfig, PolarConfig, PolarGrid, PolarLut, StridedPoints};
use libfuzzer_sys::fuzz_target;
use std::sync::{Mutex, OnceLock};

struct State {
    mapper: GridMapper<Box<[f32]>, Box<[u32]>>,
    lut: PolarLut<Box<[u32]>>,
    grid: PolarGrid<Box<[f32]>>,
}

fn state() -> &'static Mutex<State> {
    static S: OnceLock<Mutex<State>> = OnceLock::new();
    S.get_or_init(|| {
        let cfg = PolarConfig::default();
        Mutex::new(State {
            mapper: GridMapper::new_boxed(MapperConfig::default()).unwrap(),
            lut: PolarLut::new_boxed(cfg).unwrap(),
            grid: PolarGrid::new_boxed(cfg).unwrap(),
        })
    })
}

fuzz_target!(|data: &[u8]| {
    let Ok(points) = StridedPoints::from_kitti_bytes(data) else {
        assert_ne!(data.len() % 16, 0);
        return;
    };
    let mut s = state().lock().unwrap();
    let State { mapper, lut, grid } = &mut *s;
    let a = mapper.compute_exact(&points).unwrap();
    assert_eq!(a.used + a.outside_grid + a.skipped_non_finite, points.len());
    if now_and_then!(64) {
        let b = mapper.compute_polar(&points, lut, grid).unwrap();
        assert_eq!(a, b);
    }
});
