//! A `.label` file with a scan: label decoding with any byte count, then sparse encoding of
//! the pair. The count check must refuse every mismatch; what it accepts encodes cleanly, and
//! only cells holding a counted point get a class. The 12 MB of counts are made once and
//! only the cells an input touched are cleared after it; the full `encode` (every cell) runs
//! now and then (`now_and_then!` in `common.rs`), the others check the touched cells through
//! `cell` and `encode_cell`.
#![no_main]

#[macro_use]
#[path = "common.rs"]
mod common;

use arbitrary::Arbitrary;
use gridcore::{encode_cell, ClassCounts, LabelMap, Select, StridedPoints, CELLS, UNLABELED};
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
    static BUFS: OnceLock<Mutex<(ClassCounts<Box<[u16]>>, Vec<u8>)>> = OnceLock::new();
    let mut b = BUFS
        .get_or_init(|| Mutex::new((ClassCounts::new_boxed().unwrap(), vec![0; CELLS])))
        .lock()
        .unwrap();
    let (counts, grid) = &mut *b;
    let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
    let stats = counts
        .add_points(&points, &labels, &LabelMap::default(), None, Select::All)
        .unwrap();
    assert_eq!(stats.counted + stats.outside_grid + stats.skipped, n);
    let mut touched: Vec<usize> = points
        .iter()
        .filter(|p| p.is_finite())
        .filter_map(|p| gridcore::cell_of(p.x, p.y))
        .map(|c| c.linear())
        .collect();
    touched.sort_unstable();
    touched.dedup();
    if now_and_then!(256) {
        let labelled = counts.encode(grid).unwrap();
        assert!(labelled <= stats.counted && labelled <= touched.len());
        // Every labelled cell holds a point.
        let in_touched = touched.iter().filter(|&&i| grid[i] != UNLABELED).count();
        assert_eq!(in_touched, labelled);
    }
    for &i in &touched {
        let class = encode_cell(&counts.cell(i));
        assert!(class == UNLABELED || usize::from(class) < gridcore::CLASSES);
    }
    // Empty the touched cells for the next input: what clear() does to all 6 M counts.
    counts.clear_cells(touched.iter().copied());
});
