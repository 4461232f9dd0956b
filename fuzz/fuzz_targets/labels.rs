//! A `.label` file with a scan: label decoding with any byte count, then sparse encoding of
//! the pair. The count check must refuse every mismatch; what it accepts encodes cleanly.
#![no_main]

use arbitrary::Arbitrary;
use gridcore::{ClassCounts, LabelMap, Select, StridedPoints, CELLS, CLASS_COUNTS_LEN};
use libfuzzer_sys::fuzz_target;
use std::sync::{Mutex, OnceLock};

/// One fuzz case; its `Debug` output is the reproducer.
#[derive(Arbitrary, Debug)]
struct Case {
    points: Vec<[f32; 4]>,
    labels: Vec<u8>,
}

fuzz_target!(|case: Case| {
    let bytes: Vec<u8> = case
        .points
        .iter()
        .flatten()
        .flat_map(|v| v.to_ne_bytes())
        .collect();
    let n = case.points.len();
    let Ok(labels) = semgrid::kitti::parse_labels(&case.labels, n, "x.label") else {
        assert!(case.labels.len() != 4 * n);
        return;
    };
    static BUFS: OnceLock<Mutex<(Vec<u16>, Vec<u8>)>> = OnceLock::new();
    let mut b = BUFS
        .get_or_init(|| Mutex::new((vec![0; CLASS_COUNTS_LEN], vec![0; CELLS])))
        .lock()
        .unwrap();
    let (counts, grid) = &mut *b;
    let mut counts = ClassCounts::new(&mut counts[..]).unwrap();
    let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
    let stats = counts
        .add_points(&points, &labels, &LabelMap::default(), None, Select::All)
        .unwrap();
    assert_eq!(stats.counted + stats.outside_grid + stats.skipped, n);
    let labelled = counts.encode(grid).unwrap();
    assert!(labelled <= stats.counted);
});
