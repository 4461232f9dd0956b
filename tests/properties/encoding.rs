//! Cell encoding against a simple reference: random label mixes per cell (with ties, moving and
//! static points, unlabeled-only cells), and the streamed transform.

use super::strategies::kitti_bytes;
use gridcore::labels::CLASS_WEIGHTS;
use gridcore::nalgebra::{Isometry3, Translation3, UnitQuaternion};
use gridcore::{
    encode_cell, ClassCounts, LabelMap, Select, StridedPoints, CELLS, CLASSES, CLASS_COUNTS_LEN,
    COLS, UNLABELED,
};
use proptest::prelude::*;

/// Raw labels to draw from: every SemanticKITTI class, moving ones, unlabeled ones, unknown ones.
const RAW: [u16; 40] = [
    0, 1, 10, 11, 13, 15, 16, 18, 20, 30, 31, 32, 40, 44, 48, 49, 50, 51, 52, 60, 70, 71, 72, 80,
    81, 99, 252, 253, 254, 255, 256, 257, 258, 259, 2, 100, 251, 260, 1000, 65535,
];

/// The reference: weighted argmax, ties to the lower id, 255 with no labelled point.
fn reference(labels: &[u32], map: &LabelMap, select: Select) -> u8 {
    let mut n = [0u32; CLASSES];
    for &l in labels {
        let c = map.class_of(l);
        let moving = (252..=259).contains(&(l & 0xffff));
        let keep = match select {
            Select::All => true,
            Select::Static => !moving,
            Select::Moving => moving,
        };
        if c != UNLABELED && keep {
            n[c as usize] += 1;
        }
    }
    let mut best = UNLABELED;
    let mut score = 0;
    for k in 0..CLASSES {
        if n[k] * CLASS_WEIGHTS[k] > score {
            score = n[k] * CLASS_WEIGHTS[k];
            best = k as u8;
        }
    }
    best
}

fn label() -> impl Strategy<Value = u32> {
    (prop::sample::select(&RAW[..]), any::<u16>())
        .prop_map(|(raw, inst)| u32::from(raw) | u32::from(inst) << 16)
}

/// A few cells, each with its own label mix; cells are (row, col).
fn cells() -> impl Strategy<Value = Vec<((usize, usize), Vec<u32>)>> {
    prop::collection::vec(
        (
            (0usize..501, 0usize..1001),
            prop::collection::vec(label(), 1..30),
        ),
        1..8,
    )
}

fn centre(r: usize, c: usize) -> (f32, f32) {
    (
        (-50.05 + 0.1 * (c as f64 + 0.5)) as f32,
        (25.05 - 0.1 * (r as f64 + 0.5)) as f32,
    )
}

fn scan(cells: &[((usize, usize), Vec<u32>)]) -> (Vec<u8>, Vec<u32>) {
    let mut pts = Vec::new();
    let mut labels = Vec::new();
    for ((r, c), ls) in cells {
        let (x, y) = centre(*r, *c);
        for &l in ls {
            pts.push([x, y, -1.0, 0.5]);
            labels.push(l);
        }
    }
    (kitti_bytes(&pts), labels)
}

proptest! {
    #![proptest_config(super::config())]

    #[test]
    fn encode_cell_is_the_weighted_argmax(counts in prop::array::uniform12(prop_oneof![3 => Just(0u16), 2 => 0u16..6, 1 => any::<u16>()])) {
        let mut best = (0u32, UNLABELED);
        for (k, &n) in counts.iter().enumerate() {
            if u32::from(n) * CLASS_WEIGHTS[k] > best.0 {
                best = (u32::from(n) * CLASS_WEIGHTS[k], k as u8);
            }
        }
        prop_assert_eq!(encode_cell(&counts), best.1);
    }

    #[test]
    fn encoded_cells_equal_the_reference(mut cells in cells(), select in prop_oneof![Just(Select::All), Just(Select::Static), Just(Select::Moving)]) {
        // One label list per cell: merge duplicates of the same cell.
        cells.sort_by_key(|c| c.0);
        cells.dedup_by(|a, b| {
            if a.0 == b.0 {
                b.1.append(&mut a.1);
                true
            } else {
                false
            }
        });
        let map = LabelMap::default();
        let (bytes, labels) = scan(&cells);
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        let mut counts = ClassCounts::new(vec![0u16; CLASS_COUNTS_LEN]).unwrap();
        counts.add_points(&points, &labels, &map, None, select).unwrap();
        let mut out = vec![0u8; CELLS];
        let labelled = counts.encode(&mut out).unwrap();
        let mut expect_labelled = 0;
        for ((r, c), ls) in &cells {
            let want = reference(ls, &map, select);
            prop_assert_eq!(out[r * COLS + c], want, "cell ({}, {}) labels {:?}", r, c, ls);
            expect_labelled += usize::from(want != UNLABELED);
        }
        prop_assert_eq!(labelled, expect_labelled);
        // encode_over leaves cells without counted points alone.
        let mut under = vec![200u8; CELLS]; // 200: no class id, not unlabeled
        counts.encode_over(&mut under).unwrap();
        for ((r, c), ls) in &cells {
            let want = reference(ls, &map, select);
            prop_assert_eq!(under[r * COLS + c], if want == UNLABELED { 200 } else { want });
        }
        prop_assert_eq!(under.iter().filter(|&&v| v != 200).count(), expect_labelled);
    }

    #[test]
    fn a_streamed_translation_moves_the_cells(cells in cells(), dc in -20i32..20, dr in -20i32..20) {
        let map = LabelMap::default();
        let (bytes, labels) = scan(&cells);
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        // Whole cells: +dc columns is +0.1 dc m in x, +dr rows is -0.1 dr m in y.
        let iso = Isometry3::from_parts(Translation3::new(0.1 * dc as f32, -0.1 * dr as f32, 0.0), UnitQuaternion::identity());
        let mut moved = ClassCounts::new(vec![0u16; CLASS_COUNTS_LEN]).unwrap();
        let stats = moved.add_points(&points, &labels, &map, Some(&iso), Select::All).unwrap();
        let mut plain = ClassCounts::new(vec![0u16; CLASS_COUNTS_LEN]).unwrap();
        plain.add_points(&points, &labels, &map, None, Select::All).unwrap();
        let mut outside = 0;
        for ((r, c), _) in &cells {
            let (r2, c2) = (*r as i32 + dr, *c as i32 + dc);
            let here = plain.cell(r * COLS + c);
            if (0..501).contains(&r2) && (0..1001).contains(&c2) {
                let there = moved.cell(r2 as usize * COLS + c2 as usize);
                // Several source cells may land in one target; each source adds its counts.
                prop_assert!(there.iter().zip(&here).all(|(t, h)| t >= h));
            } else {
                outside += here.iter().map(|&n| n as usize).sum::<usize>();
            }
        }
        prop_assert!(stats.outside_grid >= outside);
        prop_assert_eq!(stats.counted + stats.outside_grid + stats.skipped, labels.len());
    }
}

#[test]
fn labels_must_match_points() {
    let map = LabelMap::default();
    let bytes = kitti_bytes(&[[1.0, 1.0, 0.0, 0.0]]);
    let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
    let mut counts = ClassCounts::new(vec![0u16; CLASS_COUNTS_LEN]).unwrap();
    assert_eq!(
        counts.add_points(&points, &[], &map, None, Select::All),
        Err(gridcore::Error::LengthMismatch)
    );
    assert!(ClassCounts::new(vec![0u16; CLASS_COUNTS_LEN - 1]).is_err());
}
