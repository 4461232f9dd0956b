//! The KITTI `.bin` reader and both mapper modes on arbitrary bytes: either an error or a map,
//! never a panic, and the stats always account for every point.
#![no_main]

use gridcore::{
    GridMapper, MapperConfig, PolarConfig, PolarGrid, PolarLut, StridedPoints, LAYERS_LEN,
    SCRATCH_LEN,
};
use libfuzzer_sys::fuzz_target;
use std::sync::{Mutex, OnceLock};

type Mapper = GridMapper<Vec<f32>, Vec<u32>>;

struct State {
    mapper: Mapper,
    lut: PolarLut<Vec<u32>>,
    grid: PolarGrid<Vec<f32>>,
}

fn state() -> &'static Mutex<State> {
    static S: OnceLock<Mutex<State>> = OnceLock::new();
    S.get_or_init(|| {
        let cfg = PolarConfig::default();
        let lut_len = PolarLut::<Vec<u32>>::required_len(cfg).unwrap();
        let grid_len = PolarGrid::<Vec<f32>>::required_len(cfg).unwrap();
        Mutex::new(State {
            mapper: GridMapper::new(
                vec![0.0; LAYERS_LEN],
                vec![0; SCRATCH_LEN],
                MapperConfig::default(),
            )
            .unwrap(),
            lut: PolarLut::build(vec![0; lut_len], cfg).unwrap(),
            grid: PolarGrid::new(vec![0.0; grid_len], cfg).unwrap(),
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
    let a = mapper.compute_exact(&points);
    let b = mapper.compute_polar(&points, lut, grid).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.used + a.outside_grid + a.skipped_non_finite, points.len());
});
