//! A scan computed in parts (gridcore's `compute_*_parallel`) gives the layers of the
//! single-threaded call bit for bit, whatever the number of parts and whatever order or
//! threads the tasks run on.

use super::strategies::{height_offset, kitti_bytes, point_set};
use super::{bits, lut, mapper};
use gridcore::{GridMapper, Mode, Parallel, PolarGrid, Sequential, StridedPoints, Task};
use proptest::prelude::*;

/// Runs each phase's tasks last to first: a result that depended on task order would differ.
/// (In polar mode the sparse task then runs before the ray task, which remaps no cell in the
/// first phase.)
struct Reversed;

impl Parallel for Reversed {
    fn run_tasks<T: Task>(&self, tasks: &mut [T]) {
        for t in tasks.iter_mut().rev() {
            t.run();
        }
    }
}

/// Runs each task on a thread of its own (in polar mode the ray task remaps cells in the
/// first phase until the sparse task, beside it, has finished: some, none or all).
struct Threads;

impl Parallel for Threads {
    fn run_tasks<T: Task>(&self, tasks: &mut [T]) {
        std::thread::scope(|s| {
            for t in tasks.iter_mut() {
                s.spawn(move || t.run());
            }
        });
    }
}

fn same(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| bits(*x) == bits(*y))
}

/// The layers of `points` computed in `parts` parts by `parallel`, on a gridcore mapper that
/// has seen `before` first (so that the touched-cell reset and the polar clear are covered).
fn in_parts<P: Parallel>(
    mode: Mode,
    offset: f32,
    before: &StridedPoints<'_>,
    points: &StridedPoints<'_>,
    parts: usize,
    parallel: &P,
) -> (gridcore::ScanStats, Vec<f32>) {
    let cfg = gridcore::MapperConfig::default().with_height_offset(offset);
    let mut m = GridMapper::new_boxed(cfg).unwrap();
    let table = lut();
    let mut grid = PolarGrid::new_boxed(table.config()).unwrap();
    let mut extra = vec![0f32; gridcore::parallel_extra_len(mode, parts, table.config()).unwrap()];
    let mut run = |p: &StridedPoints<'_>| match mode {
        Mode::Exact => m.compute_exact_parallel(p, &mut extra, parts, parallel),
        Mode::Polar => m.compute_polar_parallel(p, &table, &mut grid, &mut extra, parts, parallel),
    };
    run(before).unwrap();
    let stats = run(points).unwrap();
    (stats, m.layers().as_slice().to_vec())
}

proptest! {
    #![proptest_config(super::config())]

    #[test]
    fn a_scan_in_parts_equals_the_single_threaded_call(
        before in point_set(),
        points in point_set(),
        offset in prop_oneof![3 => height_offset(), 1 => Just(-0.0f32)],
        parts in 1usize..6,
        polar in any::<bool>(),
    ) {
        let mode = if polar { Mode::Polar } else { Mode::Exact };
        let (b0, b1) = (kitti_bytes(&before), kitti_bytes(&points));
        let (s0, s1) = (
            StridedPoints::from_kitti_bytes(&b0).unwrap(),
            StridedPoints::from_kitti_bytes(&b1).unwrap(),
        );
        let mut single = mapper(mode, offset);
        single.compute(&s0).unwrap();
        let want_stats = single.compute(&s1).unwrap();
        let want = single.layers().as_slice().to_vec();
        for (name, (stats, got)) in [
            ("reversed", in_parts(mode, offset, &s0, &s1, parts, &Reversed)),
            // First to last: in polar mode the ray task first, which then remaps every cell in
            // the first phase.
            ("sequential", in_parts(mode, offset, &s0, &s1, parts, &Sequential)),
            ("threads", in_parts(mode, offset, &s0, &s1, parts, &Threads)),
        ] {
            prop_assert_eq!(stats, want_stats);
            prop_assert!(same(&got, &want), "{} parts ({}, {:?}) differ from one", parts, name, mode);
        }
        // The owned mapper's path (its parts' storage grown on first use), on the mapper reused
        // from the single-threaded call.
        single.compute_parallel(&s1, parts, &Threads).unwrap();
        prop_assert!(same(single.layers().as_slice(), &want), "owned mapper, {} parts", parts);
    }
}

#[test]
fn too_many_parts_or_too_little_storage_is_an_error() {
    let mut m = GridMapper::new_boxed(gridcore::MapperConfig::default()).unwrap();
    let bytes = kitti_bytes(&[[3.0, 1.0, -1.0, 0.5]]);
    let p = StridedPoints::from_kitti_bytes(&bytes).unwrap();
    let need = gridcore::parallel_extra_len(Mode::Exact, 3, Default::default()).unwrap();
    let mut extra = vec![0f32; need - 1];
    assert_eq!(
        m.compute_exact_parallel(&p, &mut extra, 3, &Reversed),
        Err(gridcore::Error::BufferTooShort)
    );
    assert_eq!(
        m.compute_exact_parallel(&p, &mut extra, gridcore::MAX_PARTS + 1, &Reversed),
        Err(gridcore::Error::InvalidConfig)
    );
    assert_eq!(
        m.compute_exact_parallel(&p, &mut extra, 0, &Reversed),
        Err(gridcore::Error::InvalidConfig)
    );
}

/// Exact mode deals points out to its parts by chunks of 256 (see `gridcore::parallel`), which
/// the point sets above are too small to reach: a scan of 40,000 of their points, for every
/// part of every chunk, in several splits and on threads.
#[test]
fn a_large_scan_in_parts_equals_the_single_threaded_call() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let mut points = Vec::new();
    while points.len() < 40_000 {
        points.extend(point_set().new_tree(&mut runner).unwrap().current());
    }
    let before = &points[..points.len() / 3];
    let (b0, b1) = (kitti_bytes(before), kitti_bytes(&points));
    let (s0, s1) = (
        StridedPoints::from_kitti_bytes(&b0).unwrap(),
        StridedPoints::from_kitti_bytes(&b1).unwrap(),
    );
    for mode in [Mode::Exact, Mode::Polar] {
        let mut single = mapper(mode, 1.73);
        single.compute(&s0).unwrap();
        let want_stats = single.compute(&s1).unwrap();
        let want = single.layers().as_slice().to_vec();
        for (parts, name, (stats, got)) in [
            (2, "threads", in_parts(mode, 1.73, &s0, &s1, 2, &Threads)),
            (3, "reversed", in_parts(mode, 1.73, &s0, &s1, 3, &Reversed)),
            (
                2,
                "sequential",
                in_parts(mode, 1.73, &s0, &s1, 2, &Sequential),
            ),
            (16, "threads", in_parts(mode, 1.73, &s0, &s1, 16, &Threads)),
        ] {
            assert_eq!(stats, want_stats, "{parts} parts ({name}, {mode:?})");
            assert!(
                same(&got, &want),
                "{parts} parts ({name}, {mode:?}) differ from one"
            );
        }
    }
}
