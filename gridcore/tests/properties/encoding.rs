//! Cell encoding against a reference written from the label table and definitions of docs/definitions.md
//! alone (its own raw-label table, weights, cell formula and transforms; nothing of gridcore's
//! but the code under test): random label mixes per cell (ties, moving and static points,
//! unlabeled and unknown labels, points with a NaN intensity), streamed rotations, reflections
//! and translations, and whole grids compared for exact equality.

use super::labels::{argmax, class_of_raw, is_moving, CLASSES, UNLABELED};
use super::reference;
use super::strategies::kitti_bytes;
use gridcore::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use gridcore::{encode_cell, ClassCounts, LabelMap, Select, StridedPoints, CELLS};
use proptest::prelude::*;

const COLS: usize = 1001;

/// Raw labels to draw from: every SemanticKITTI class, moving ones, unlabeled ones, unknown ones.
const RAW: [u16; 40] = [
    0, 1, 10, 11, 13, 15, 16, 18, 20, 30, 31, 32, 40, 44, 48, 49, 50, 51, 52, 60, 70, 71, 72, 80,
    81, 99, 252, 253, 254, 255, 256, 257, 258, 259, 2, 100, 251, 260, 1000, 65535,
];

fn selected(word: u32, select: Select) -> bool {
    let moving = is_moving(word);
    match select {
        Select::All => true,
        Select::Static => !moving,
        Select::Moving => moving,
    }
}

/// A rigid motion of the plane as the reference applies it, in f64: rotate by `angle` about z
/// (after mirroring y when `mirror_y`: a half turn about the x axis), then translate.
#[derive(Clone, Copy, Debug)]
struct Motion {
    angle: f64,
    mirror_y: bool,
    tx: f64,
    ty: f64,
}

impl Motion {
    fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let y = if self.mirror_y { -y } else { y };
        let (s, c) = self.angle.sin_cos();
        (c * x - s * y + self.tx, s * x + c * y + self.ty)
    }

    /// The same motion for gridcore, built from nalgebra's own constructors.
    fn isometry(&self) -> Isometry3<f32> {
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.angle as f32);
        let flip = if self.mirror_y {
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI)
        } else {
            UnitQuaternion::identity()
        };
        Isometry3::from_parts(
            Translation3::new(self.tx as f32, self.ty as f32, 0.0),
            turn * flip,
        )
    }
}

/// What the reference counted: points counted, outside the grid, skipped.
type Tally = (usize, usize, usize);

/// The reference grid of a scan: each finite point (all four fields) whose label is selected
/// and not unlabeled, moved by `motion`, counted in the cell of the formula of docs/definitions.md; then the
/// argmax per cell. The other points are skipped, or outside the grid.
fn reference_grid(
    points: &[[f32; 4]],
    labels: &[u32],
    motion: Option<Motion>,
    select: Select,
) -> (Vec<u8>, Tally) {
    let mut counts = vec![[0u32; CLASSES]; CELLS];
    let mut tally = (0, 0, 0);
    for (p, &word) in points.iter().zip(labels) {
        let class = class_of_raw(word);
        if class == UNLABELED || !selected(word, select) || !p.iter().all(|v| v.is_finite()) {
            tally.2 += 1;
            continue;
        }
        let (x, y) = match motion {
            Some(m) => m.apply(f64::from(p[0]), f64::from(p[1])),
            None => (f64::from(p[0]), f64::from(p[1])),
        };
        let (u, v) = reference::uv(x, y);
        let (c, r) = (u.floor(), v.floor());
        if (0.0..COLS as f64).contains(&c) && (0.0..501.0).contains(&r) {
            counts[r as usize * COLS + c as usize][usize::from(class)] += 1;
            tally.0 += 1;
        } else {
            tally.1 += 1;
        }
    }
    (counts.iter().map(argmax).collect(), tally)
}

/// Whether `(x, y)` lies within `margin` m of a cell border, where f32 and f64 arithmetic could
/// pick different cells.
fn near_border(x: f64, y: f64, margin: f64) -> bool {
    let (u, v) = reference::uv(x, y);
    let d = |t: f64| (t - t.round()).abs() * 0.1;
    d(u) < margin || d(v) < margin
}

fn label() -> impl Strategy<Value = u32> {
    (prop::sample::select(&RAW[..]), any::<u16>())
        .prop_map(|(raw, inst)| u32::from(raw) | u32::from(inst) << 16)
}

/// A few cells, each with its own label mix, its points anywhere inside the cell; a point in
/// ten has a NaN intensity (the layers skip it, so encoding must too).
fn labelled_points() -> impl Strategy<Value = (Vec<[f32; 4]>, Vec<u32>)> {
    prop::collection::vec(
        (
            (0usize..501, 0usize..1001),
            prop::collection::vec((label(), 0.02f64..0.98, 0.02f64..0.98, 0u8..10), 1..30),
        ),
        1..8,
    )
    .prop_map(|cells| {
        let mut pts = Vec::new();
        let mut labels = Vec::new();
        for ((r, c), members) in cells {
            for (word, fu, fv, nan) in members {
                let x = -50.05 + 0.1 * (c as f64 + fu);
                let y = 25.05 - 0.1 * (r as f64 + fv);
                let intensity = if nan == 0 { f32::NAN } else { 0.5 };
                pts.push([x as f32, y as f32, -1.0, intensity]);
                labels.push(word);
            }
        }
        (pts, labels)
    })
}

fn motion() -> impl Strategy<Value = Motion> {
    (
        prop_oneof![
            Just(0.0),
            Just(std::f64::consts::FRAC_PI_2),
            Just(std::f64::consts::PI),
            Just(-std::f64::consts::FRAC_PI_2),
            -std::f64::consts::PI..std::f64::consts::PI,
        ],
        any::<bool>(),
        -30.0f64..30.0,
        -15.0f64..15.0,
    )
        .prop_map(|(angle, mirror_y, tx, ty)| Motion {
            angle,
            mirror_y,
            tx,
            ty,
        })
}

fn encode(counts: &ClassCounts<Vec<u16>>) -> Vec<u8> {
    let mut out = vec![0u8; CELLS];
    counts.encode(&mut out).unwrap();
    out
}

proptest! {
    #![proptest_config(super::config())]

    #[test]
    fn encode_cell_is_the_weighted_argmax(counts in prop::array::uniform12(prop_oneof![3 => Just(0u16), 2 => 0u16..6, 1 => any::<u16>()])) {
        let n = counts.map(u32::from);
        prop_assert_eq!(encode_cell(&counts), argmax(&n));
    }

    #[test]
    fn encoded_grids_equal_the_reference(
        (points, labels) in labelled_points(),
        select in prop_oneof![Just(Select::All), Just(Select::Static), Just(Select::Moving)],
    ) {
        let bytes = kitti_bytes(&points);
        let sp = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        let mut counts = ClassCounts::new(vec![0u16; CELLS * CLASSES]).unwrap();
        let stats = counts.add_points(&sp, &labels, &LabelMap::default(), None, select).unwrap();
        let out = encode(&counts);
        let (want, tally) = reference_grid(&points, &labels, None, select);
        prop_assert_eq!((stats.counted, stats.outside_grid, stats.skipped), tally);
        prop_assert!(out == want, "{} cells differ", out.iter().zip(&want).filter(|(a, b)| a != b).count());
        let labelled = want.iter().filter(|&&c| c != UNLABELED).count();
        prop_assert_eq!(counts.encode(&mut vec![0u8; CELLS]).unwrap(), labelled);
        // encode_over leaves the cells without a counted point as they were.
        let mut under = vec![200u8; CELLS]; // 200: no class id, not unlabeled
        prop_assert_eq!(counts.encode_over(&mut under).unwrap(), labelled);
        let over: Vec<u8> = want.iter().map(|&c| if c == UNLABELED { 200 } else { c }).collect();
        prop_assert!(under == over);
    }

    #[test]
    fn streamed_rotations_reflections_and_translations_equal_the_reference(
        (points, labels) in labelled_points(),
        m in motion(),
    ) {
        // Points that the motion puts within 0.1 mm of a cell border are left out: there f32
        // (gridcore) and f64 (the reference) may rightly pick different cells.
        let (points, labels): (Vec<[f32; 4]>, Vec<u32>) = points
            .into_iter()
            .zip(labels)
            .filter(|(p, _)| {
                let (x, y) = m.apply(f64::from(p[0]), f64::from(p[1]));
                !near_border(x, y, 1e-4)
            })
            .unzip();
        let bytes = kitti_bytes(&points);
        let sp = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        let mut counts = ClassCounts::new(vec![0u16; CELLS * CLASSES]).unwrap();
        let stats = counts
            .add_points(&sp, &labels, &LabelMap::default(), Some(&m.isometry()), Select::All)
            .unwrap();
        let out = encode(&counts);
        let (want, tally) = reference_grid(&points, &labels, Some(m), Select::All);
        prop_assert_eq!((stats.counted, stats.outside_grid, stats.skipped), tally);
        prop_assert!(out == want, "{:?}: {} cells differ", m, out.iter().zip(&want).filter(|(a, b)| a != b).count());
    }
}

#[test]
fn a_quarter_turn_and_a_mirror_move_a_cell_where_the_hand_says() {
    // A road point in cell (row 100, col 700): x = -50.05 + 70.05 = 20.0 m, y = 25.05 - 10.05 =
    // 15.0 m (centre). A quarter turn counter-clockwise takes (x, y) to (-y, x) = (-15, 20):
    // col = floor((-15 + 50.05) / 0.1) = 350, row = floor((25.05 - 20) / 0.1) = 50. Mirroring y
    // instead takes it to (20, -15): col 700, row = floor(40.05 / 0.1) = 400.
    let bytes = kitti_bytes(&[[20.0, 15.0, -1.0, 0.3]]);
    let sp = StridedPoints::from_kitti_bytes(&bytes).unwrap();
    for (m, row, col) in [
        (
            Motion {
                angle: std::f64::consts::FRAC_PI_2,
                mirror_y: false,
                tx: 0.0,
                ty: 0.0,
            },
            50,
            350,
        ),
        (
            Motion {
                angle: 0.0,
                mirror_y: true,
                tx: 0.0,
                ty: 0.0,
            },
            400,
            700,
        ),
    ] {
        let mut counts = ClassCounts::new(vec![0u16; CELLS * CLASSES]).unwrap();
        counts
            .add_points(
                &sp,
                &[40],
                &LabelMap::default(),
                Some(&m.isometry()),
                Select::All,
            )
            .unwrap();
        let out = encode(&counts);
        assert_eq!(out[row * COLS + col], 4, "{m:?}");
        assert_eq!(out.iter().filter(|&&c| c != UNLABELED).count(), 1);
    }
}

#[test]
fn labels_must_match_points() {
    let map = LabelMap::default();
    let bytes = kitti_bytes(&[[1.0, 1.0, 0.0, 0.0]]);
    let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
    let mut counts = ClassCounts::new(vec![0u16; CELLS * CLASSES]).unwrap();
    assert_eq!(
        counts.add_points(&points, &[], &map, None, Select::All),
        Err(gridcore::Error::LengthMismatch)
    );
    assert!(ClassCounts::new(vec![0u16; CELLS * CLASSES - 1]).is_err());
}
