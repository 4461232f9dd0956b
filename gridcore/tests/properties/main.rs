//! Property tests of gridcore against the reference definitions (one test binary; strategies in
//! `strategies`, the reference in `reference`).
//!
//! Tolerances:
//! - sparse layers: min / max detected height bit-equal; intensity (accumulated in f32) within
//!   `n * 1.2e-7 * max(1, |mean|)` of the f64 mean of the cell's `n` points;
//! - observability equal, except in cells that some ray touches within 1e-9 cell units of a
//!   corner or border (the reference then gives a range: `strict <= exact <= loose`);
//! - min observed height within 2e-6 m (one f32 rounding of a height up to ~10 m) of the
//!   reference minimum, over the same strict / loose ray sets.

// Test code runs hosted, with threads and collections: `std` is the natural spelling here
// (gridcore's own code keeps to `core`).
#![allow(clippy::std_instead_of_core)]

mod encoding;
#[path = "../../../tests/common/labels.rs"]
mod labels;
mod no_panic;
mod parallel;
mod reference;
mod strategies;

use gridcore::{
    GridMapper, Layer, MapperConfig, OwnedMapper, PointLayout, SharedLut, StridedPoints, CELLS,
    COLS, LAYERS_LEN, SCRATCH_LEN,
};
use proptest::prelude::*;
use std::sync::OnceLock;
use strategies::{height_offset, kitti_bytes, point_set};

/// The polar table, built once for all tests of this binary.
fn lut() -> SharedLut {
    static LUT: OnceLock<SharedLut> = OnceLock::new();
    LUT.get_or_init(|| gridcore::shared_lut(gridcore::PolarConfig::default()).expect("lut"))
        .clone()
}

/// gridcore's owned mapper in `mode`, sharing the one table.
fn mapper(mode: gridcore::Mode, offset: f32) -> OwnedMapper {
    let cfg = MapperConfig::default().with_height_offset(offset);
    OwnedMapper::with_optional_lut(mode, cfg, (mode == gridcore::Mode::Polar).then(lut))
        .expect("mapper")
}

fn bits(v: f32) -> u32 {
    v.to_bits()
}

fn check_against_reference(points: &[[f32; 4]], offset: f32) -> Result<(), TestCaseError> {
    let bytes = kitti_bytes(points);
    let sp = StridedPoints::from_kitti_bytes(&bytes).unwrap();
    let mut m = mapper(gridcore::Mode::Exact, offset);
    let stats = m.compute(&sp).unwrap();
    prop_assert_eq!(stats.points, points.len());
    prop_assert_eq!(
        stats.used + stats.outside_grid + stats.skipped_non_finite,
        points.len()
    );
    let finite = points
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .count();
    prop_assert_eq!(stats.skipped_non_finite, points.len() - finite);

    let layers = m.layers();
    let sparse = reference::sparse(points, offset);
    prop_assert_eq!(stats.used, sparse.values().map(|c| c.n).sum::<usize>());
    let dense = reference::dense(points, offset);
    let (int, lo, hi) = (
        layers.layer(Layer::Intensity),
        layers.layer(Layer::MinDetectedHeight),
        layers.layer(Layer::MaxDetectedHeight),
    );
    let (obs, minh) = (
        layers.layer(Layer::Observability),
        layers.layer(Layer::MinObservedHeight),
    );
    for i in 0..CELLS {
        let key = ((i / COLS) as i64, (i % COLS) as i64);
        match sparse.get(&key) {
            Some(c) => {
                let mean = c.sum / c.n as f64;
                let tol = c.n as f64 * 1.2e-7 * mean.abs().max(1.0);
                prop_assert!(
                    (int[i] as f64 - mean).abs() <= tol,
                    "intensity at {:?}: {} vs {}",
                    key,
                    int[i],
                    mean
                );
                prop_assert_eq!(bits(lo[i]), bits(c.min_z as f32), "min height at {:?}", key);
                prop_assert_eq!(bits(hi[i]), bits(c.max_z as f32), "max height at {:?}", key);
            }
            None => {
                prop_assert!(
                    int[i].is_nan() && lo[i].is_nan() && hi[i].is_nan(),
                    "cell {:?} should be empty",
                    key
                );
            }
        }
        match dense.get(&key) {
            Some(d) => {
                let o = obs[i] as u32;
                prop_assert!(obs[i] == o as f32, "observability not a count");
                prop_assert!(
                    d.strict <= o && o <= d.loose,
                    "observability at {:?}: {} not in [{}, {}]",
                    key,
                    o,
                    d.strict,
                    d.loose
                );
                if o > 0 {
                    let h = minh[i] as f64;
                    prop_assert!(
                        h >= d.min_h_loose - 2e-6 && h <= d.min_h_strict + 2e-6,
                        "min observed height at {:?}: {} not in [{}, {}]",
                        key,
                        h,
                        d.min_h_loose,
                        d.min_h_strict
                    );
                } else {
                    prop_assert!(minh[i].is_nan());
                }
            }
            None => {
                prop_assert_eq!(obs[i], 0.0, "cell {:?} should have no transmission", key);
                prop_assert!(minh[i].is_nan());
            }
        }
    }
    Ok(())
}

/// 64 cases per property; failures are kept next to this file, committed, and replayed first.
fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 64,
        failure_persistence: Some(Box::new(
            proptest::test_runner::FileFailurePersistence::Direct(
                "tests/properties/main.proptest-regressions",
            ),
        )),
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn exact_equals_reference(points in point_set(), offset in height_offset()) {
        check_against_reference(&points, offset)?;
    }

    #[test]
    fn polar_sparse_layers_are_bit_identical_to_exact(points in point_set(), offset in height_offset()) {
        let bytes = kitti_bytes(&points);
        let sp = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        let mut e = mapper(gridcore::Mode::Exact, offset);
        let mut p = mapper(gridcore::Mode::Polar, offset);
        prop_assert_eq!(e.compute(&sp).unwrap(), p.compute(&sp).unwrap());
        for layer in [Layer::Intensity, Layer::MinDetectedHeight, Layer::MaxDetectedHeight] {
            let (a, b) = (e.layers().layer(layer), p.layers().layer(layer));
            prop_assert!(a.iter().zip(b).all(|(x, y)| bits(*x) == bits(*y)), "{:?} differs", layer);
        }
    }

    #[test]
    fn a_reused_mapper_equals_a_fresh_one(
        scans in prop::collection::vec(point_set(), 2..5),
        polar in any::<bool>(),
    ) {
        // Several scans: each empties the cells of the scan before (which the mapper keeps
        // in a list), and in exact mode the rays borrow the counts first.
        let mode = if polar { gridcore::Mode::Polar } else { gridcore::Mode::Exact };
        let mut reused = mapper(mode, 0.0);
        for (k, scan) in scans.iter().enumerate() {
            let bytes = kitti_bytes(scan);
            let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
            reused.compute(&points).unwrap();
            let mut fresh = mapper(mode, 0.0);
            fresh.compute(&points).unwrap();
            let (a, b) = (reused.layers().as_slice(), fresh.layers().as_slice());
            prop_assert!(a.iter().zip(b).all(|(x, y)| bits(*x) == bits(*y)), "scan {}", k);
        }
    }

    #[test]
    fn strided_pcl_layout_equals_kitti_layout(points in point_set()) {
        // pcl::PointXYZI: x y z pad intensity pad pad pad (32 bytes), with junk in the padding.
        let mut pcl = Vec::new();
        for p in &points {
            for v in [p[0], p[1], p[2], 7.0, p[3], -1.0, f32::NAN, 3.0] {
                pcl.extend_from_slice(&v.to_ne_bytes());
            }
        }
        let a = StridedPoints::new(&pcl, points.len(), PointLayout::PCL_XYZI).unwrap();
        let kb = kitti_bytes(&points);
        let b = StridedPoints::from_kitti_bytes(&kb).unwrap();
        let mut ma = mapper(gridcore::Mode::Exact, 0.0);
        let mut mb = mapper(gridcore::Mode::Exact, 0.0);
        prop_assert_eq!(ma.compute(&a).unwrap(), mb.compute(&b).unwrap());
        prop_assert!(ma.layers().as_slice().iter().zip(mb.layers().as_slice()).all(|(x, y)| bits(*x) == bits(*y)));
    }

    #[test]
    fn any_layout_and_buffer_is_an_error_or_a_map(
        data in prop::collection::vec(any::<u8>(), 0..256),
        count in 0usize..40,
        stride in 0usize..40,
        offs in prop::array::uniform4(0usize..48),
    ) {
        let layout = PointLayout { stride, x: offs[0], y: offs[1], z: offs[2], intensity: offs[3] };
        if let Ok(sp) = StridedPoints::new(&data, count, layout) {
            let mut m = GridMapper::new(vec![0.0f32; LAYERS_LEN], vec![0u32; SCRATCH_LEN], MapperConfig::default()).unwrap();
            let s = m.compute_exact(&sp).unwrap();
            prop_assert_eq!(s.used + s.outside_grid + s.skipped_non_finite, count);
        }
    }
}

#[test]
fn storage_of_the_wrong_length_is_refused() {
    let short = GridMapper::new(
        vec![0.0f32; LAYERS_LEN - 1],
        vec![0u32; SCRATCH_LEN],
        MapperConfig::default(),
    );
    assert_eq!(short.unwrap_err(), gridcore::Error::BufferTooShort);
    let short = GridMapper::new(
        vec![0.0f32; LAYERS_LEN],
        vec![0u32; SCRATCH_LEN - 1],
        MapperConfig::default(),
    );
    assert_eq!(short.unwrap_err(), gridcore::Error::BufferTooShort);
    let bad = GridMapper::new(
        vec![0.0f32; LAYERS_LEN],
        vec![0u32; SCRATCH_LEN],
        MapperConfig::default().with_height_offset(f32::NAN),
    );
    assert_eq!(bad.unwrap_err(), gridcore::Error::InvalidConfig);
}

#[test]
fn hand_computed_rays() {
    // One point 1 m ahead, 1 m below: the ray crosses cols 500..=509 of row 250, descending,
    // so each cell's lowest z is at its exit border.
    let pts = [[1.0f32, 0.0, -1.0, 0.25]];
    check_against_reference(&pts, 0.0).unwrap();
    let bytes = kitti_bytes(&pts);
    let mut m = mapper(gridcore::Mode::Exact, 0.0);
    m.compute(&StridedPoints::from_kitti_bytes(&bytes).unwrap())
        .unwrap();
    let l = m.layers();
    let obs = l.layer(Layer::Observability);
    assert_eq!(obs.iter().sum::<f32>(), 10.0);
    let c = gridcore::CellIndex::new(250, 505).unwrap();
    assert_eq!(l.get(Layer::Observability, c), 1.0);
    // Exit of col 505 at x = 0.55 m: z = -0.55.
    assert!((l.get(Layer::MinObservedHeight, c) + 0.55).abs() < 1e-6);
    let own = gridcore::cell_of(1.0, 0.0).unwrap();
    assert_eq!(l.get(Layer::Observability, own), 0.0);
    assert_eq!(l.get(Layer::Intensity, own), 0.25);
    assert_eq!(l.get(Layer::MinDetectedHeight, own), -1.0);
}
