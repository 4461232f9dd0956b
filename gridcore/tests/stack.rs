//! How much stack gridcore's public calls need: the table build on a thread whose stack is
//! [`BUILD_STACK`], every call that works on whole grids on one of [`STACK`]. A call that needs
//! more overflows the stack, which aborts this test's process with the thread's name (the test
//! fails). `STACK_KB=n` (and `BUILD_STACK_KB=n`) run them on smaller stacks, to find the need.
//!
//! docs/rust.md gives these figures to firmware and embedded users, whose stacks are small: keep
//! them equal. Measured: the build 96-104 KiB (test and release profiles), the rest 24-32 KiB
//! (test profile; less than 24 KiB in release).

use gridcore::{
    parallel_extra_len, ClassCounts, ConfusionMatrix, GridMapper, LabelMap, MapperConfig, Mode,
    PolarConfig, PolarGrid, PolarLut, Select, Sequential, StridedPoints, CELLS, CLASS_COUNTS_LEN,
    DEFAULT_LUT_LEN, LAYERS_LEN, SCRATCH_LEN,
};

/// The stack `PolarLut::build` must fit (its sampling scratch is about 80 KiB).
const BUILD_STACK: usize = 128 * 1024;
/// The stack every other call must fit.
const STACK: usize = 48 * 1024;

/// A scan of rings of points around the sensor, out to beyond the grid, in KITTI's layout,
/// with a label word per point.
fn scan() -> (Vec<u8>, Vec<u32>) {
    let (mut bytes, mut labels) = (Vec::new(), Vec::new());
    for ring in 0..32 {
        let r = 2.0 + 2.5 * ring as f32;
        let z = -1.7 + 0.1 * ring as f32;
        for k in 0..1500 {
            let a = k as f32 * core::f32::consts::TAU / 1500.0;
            for v in [r * a.cos(), r * a.sin(), z, 0.25] {
                bytes.extend_from_slice(&v.to_ne_bytes());
            }
            labels.push([40u32, 10, 252, 50][k % 4]);
        }
    }
    (bytes, labels)
}

/// Runs `f` on a thread named `name` (the name an overflow reports) with a stack of `bytes`,
/// or of `$var` KiB where that is set.
fn on_small_stack<T: Send>(name: &str, bytes: usize, var: &str, f: impl FnOnce() -> T + Send) -> T {
    let stack = std::env::var(var)
        .map(|k| k.parse::<usize>().unwrap() * 1024)
        .unwrap_or(bytes);
    std::thread::scope(|scope| {
        std::thread::Builder::new()
            .name(name.into())
            .stack_size(stack)
            .spawn_scoped(scope, f)
            .unwrap()
            .join()
            .unwrap()
    })
}

#[test]
fn every_whole_grid_call_fits_a_small_stack() {
    let (bytes, labels) = scan();
    let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
    let config = PolarConfig::default();
    let lut = on_small_stack("PolarLut::build", BUILD_STACK, "BUILD_STACK_KB", || {
        PolarLut::build(vec![0u32; DEFAULT_LUT_LEN], config).unwrap()
    });
    let lut = &lut;
    on_small_stack("GridMapper", STACK, "STACK_KB", move || {
        let mut grid = PolarGrid::new(
            vec![0.0f32; PolarGrid::<&mut [f32]>::required_len(config).unwrap()],
            config,
        )
        .unwrap();
        let mut mapper = GridMapper::new(
            vec![0.0f32; LAYERS_LEN],
            vec![0u32; SCRATCH_LEN],
            MapperConfig::default(),
        )
        .unwrap();
        assert!(mapper.compute_exact(&points).unwrap().used > 0);
        assert!(mapper.compute_polar(&points, lut, &mut grid).unwrap().used > 0);
        let parts = 4;
        let mut extra = vec![0.0f32; parallel_extra_len(Mode::Exact, parts, config).unwrap()];
        let stats = mapper.compute_exact_parallel(&points, &mut extra, parts, &Sequential);
        assert!(stats.unwrap().used > 0);
        let mut extra = vec![0.0f32; parallel_extra_len(Mode::Polar, parts, config).unwrap()];
        let stats =
            mapper.compute_polar_parallel(&points, lut, &mut grid, &mut extra, parts, &Sequential);
        assert!(stats.unwrap().used > 0);
    });
    on_small_stack("ClassCounts", STACK, "STACK_KB", move || {
        let map = LabelMap::default();
        let mut counts = ClassCounts::new(vec![0u16; CLASS_COUNTS_LEN]).unwrap();
        let moved = gridcore::nalgebra::Isometry3::translation(1.0, -2.0, 0.0);
        for (transform, select) in [(None, Select::Static), (Some(&moved), Select::Moving)] {
            let stats = counts.add_points(&points, &labels, &map, transform, select);
            assert!(stats.unwrap().counted > 0);
        }
        let mut classes = vec![0u8; CELLS];
        assert!(counts.encode(&mut classes).unwrap() > 0);
        assert!(counts.encode_over(&mut classes).unwrap() > 0);
        let mut confusion = ConfusionMatrix::new();
        confusion.add(&classes, &classes).unwrap();
        assert!(confusion.miou().is_some());
    });
}
