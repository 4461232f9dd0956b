//! Dense and sparse ground truth on a simulated sequence, against a simple reference written in
//! this test (f64 transforms, a hash map of per-cell counts).

use gridcore::labels::CLASS_WEIGHTS;
use gridcore::{LabelMap, CELLS, CLASSES, COLS, UNLABELED};
use nalgebra::{Matrix4, Vector4};
use semgrid::groundtruth::{GtBuilder, LabelledScan, ScanCache};
use semgrid::kitti::Sequence;
use std::collections::HashMap;
use std::sync::OnceLock;

const SCANS: usize = 12;

struct Fixture {
    _dir: tempfile::TempDir,
    seq: Sequence,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let cfg = semgrid::simulate::SimConfig {
            scans: SCANS,
            // A street with building fronts ~11-16 m from the sensor. Seed 11 draws a narrow
            // one (fronts at 7.8 m), seen at such grazing angles that scans 0 and 11 see
            // different parts of the fronts: 0.846 overlap with the right poses, against 0.94-0.96
            // for seeds 12-14, so the pose-chain test below measured visibility, not poses.
            seed: 12,
            ..Default::default()
        };
        semgrid::simulate::simulate(dir.path(), &cfg, &|| {}).unwrap();
        let seq = Sequence::open(dir.path(), "00", true).unwrap();
        Fixture { _dir: dir, seq }
    })
}

fn cell(x: f64, y: f64) -> Option<usize> {
    let (u, v) = ((x + 50.05) / 0.1, (25.05 - y) / 0.1);
    ((0.0..1001.0).contains(&u) && (0.0..501.0).contains(&v))
        .then(|| v as usize * COLS + u as usize)
}

fn points(scan: &LabelledScan) -> Vec<([f64; 3], u32)> {
    scan.bytes
        .chunks_exact(16)
        .zip(&scan.labels)
        .map(|(c, &l)| {
            let f = |k: usize| f32::from_le_bytes(c[k * 4..k * 4 + 4].try_into().unwrap()) as f64;
            ([f(0), f(1), f(2)], l)
        })
        .collect()
}

fn argmax(counts: &[u32; CLASSES]) -> u8 {
    let mut best = (0u32, UNLABELED);
    for k in 0..CLASSES {
        let s = counts[k] * CLASS_WEIGHTS[k];
        if s > best.0 {
            best = (s, k as u8);
        }
    }
    best.1
}

/// The reference dense ground truth of scan position `t` over scan positions `near`.
fn reference_dense(
    seq: &Sequence,
    t: usize,
    near: &[usize],
    pose: impl Fn(usize) -> Matrix4<f64>,
) -> Vec<u8> {
    let map = LabelMap::default();
    let to_here = pose(t).try_inverse().unwrap();
    let mut stat: HashMap<usize, [u32; CLASSES]> = HashMap::new();
    for &k in near {
        let scan = LabelledScan::read(&seq.scans[k]).unwrap();
        let m = to_here * pose(k);
        for (p, l) in points(&scan) {
            let c = map.class_of(l);
            if c == UNLABELED || LabelMap::is_moving(l) {
                continue;
            }
            let q = m * Vector4::new(p[0], p[1], p[2], 1.0);
            if let Some(i) = cell(q.x, q.y) {
                stat.entry(i).or_default()[c as usize] += 1;
            }
        }
    }
    let mut out = vec![UNLABELED; CELLS];
    for (i, c) in &stat {
        out[*i] = argmax(c);
    }
    let current = LabelledScan::read(&seq.scans[t]).unwrap();
    let mut moving: HashMap<usize, [u32; CLASSES]> = HashMap::new();
    for (p, l) in points(&current) {
        let c = map.class_of(l);
        if c != UNLABELED && LabelMap::is_moving(l) {
            if let Some(i) = cell(p[0], p[1]) {
                moving.entry(i).or_default()[c as usize] += 1;
            }
        }
    }
    for (i, c) in &moving {
        out[*i] = argmax(c);
    }
    out
}

fn velodyne_pose(seq: &Sequence, k: usize) -> Matrix4<f64> {
    seq.poses.as_ref().unwrap()[seq.scans[k].index]
}

#[test]
fn dense_ground_truth_equals_the_reference_and_has_no_moving_trail() {
    let f = fixture();
    let mut gt = GtBuilder::new(LabelMap::default(), 50.0).unwrap();
    let mut cache = ScanCache::default();
    let mut out = vec![0u8; CELLS];
    for t in [0, SCANS / 2, SCANS - 1] {
        let near = gt.neighbours(&f.seq, t).unwrap();
        assert_eq!(near.len(), SCANS, "all {SCANS} scans lie within 100 m");
        let stats = gt.dense(&f.seq, t, &mut cache, &mut out).unwrap();
        assert_eq!(stats.aggregated, SCANS);
        assert!(
            stats.moving_cells > 0,
            "the simulated street has moving objects in view"
        );
        let reference = reference_dense(&f.seq, t, &near, |k| velodyne_pose(&f.seq, k));
        let labelled = reference.iter().filter(|&&c| c != UNLABELED).count();
        let differ = out.iter().zip(&reference).filter(|(a, b)| a != b).count();
        // f32 transforms against the reference's f64 ones move a few points across a border.
        assert!(
            differ as f64 <= 0.002 * labelled as f64,
            "frame {t}: {differ} of {labelled} labelled cells differ from the reference"
        );

        // No trail: where other scans' moving points land, and the current scan has no moving
        // point, the dense ground truth holds what the static points say, never a moving class.
        let here = LabelledScan::read(&f.seq.scans[t]).unwrap();
        let current_moving: std::collections::HashSet<usize> = points(&here)
            .into_iter()
            .filter(|(_, l)| LabelMap::is_moving(*l))
            .filter_map(|(p, _)| cell(p[0], p[1]))
            .collect();
        let to_here = velodyne_pose(&f.seq, t).try_inverse().unwrap();
        let mut trail = 0;
        let mut smeared = 0;
        for k in (0..SCANS).filter(|&k| k != t) {
            let scan = LabelledScan::read(&f.seq.scans[k]).unwrap();
            let m = to_here * velodyne_pose(&f.seq, k);
            for (p, l) in points(&scan) {
                if !LabelMap::is_moving(l) {
                    continue;
                }
                let q = m * Vector4::new(p[0], p[1], p[2], 1.0);
                if let Some(i) = cell(q.x, q.y) {
                    if !current_moving.contains(&i) {
                        trail += 1;
                        if out[i] != reference[i] || (out[i] < 4 && reference[i] >= 4) {
                            smeared += 1;
                        }
                    }
                }
            }
        }
        assert!(
            trail > 100,
            "other scans' moving points should fall outside the current ones"
        );
        assert!(
            smeared <= trail / 500,
            "frame {t}: {smeared} of {trail} trail cells smeared"
        );
    }
}

#[test]
fn dense_ground_truth_labels_many_more_cells_than_sparse() {
    let f = fixture();
    let mut gt = GtBuilder::new(LabelMap::default(), 50.0).unwrap();
    let mut cache = ScanCache::default();
    let (mut sparse, mut dense) = (vec![0u8; CELLS], vec![0u8; CELLS]);
    let t = SCANS / 2;
    let scan = LabelledScan::read(&f.seq.scans[t]).unwrap();
    let s = gt.sparse(&scan, &mut sparse).unwrap();
    let d = gt
        .dense(&f.seq, t, &mut cache, &mut dense)
        .unwrap()
        .labelled;
    let (ps, pd) = (1.0 - s as f64 / CELLS as f64, 1.0 - d as f64 / CELLS as f64);
    println!(
        "unlabeled: sparse {:.1} %, dense {:.1} %",
        ps * 100.0,
        pd * 100.0
    );
    assert!(
        ps > 0.9,
        "a single scan leaves most cells unlabeled (paper: 91 %)"
    );
    assert!(
        d as f64 > 2.0 * s as f64,
        "dense {d} vs sparse {s} labelled cells"
    );
    // Every sparse static label is kept or outvoted, never erased: labelled sparse cells stay labelled.
    assert!(sparse
        .iter()
        .zip(&dense)
        .all(|(s, d)| *s == UNLABELED || *d != UNLABELED));
}

#[test]
fn static_objects_seen_from_several_poses_land_in_the_same_cells() {
    let f = fixture();
    let building = 7u8;
    let map = LabelMap::default();
    let cells_of = |k: usize, m: &Matrix4<f64>| -> std::collections::HashSet<usize> {
        let scan = LabelledScan::read(&f.seq.scans[k]).unwrap();
        points(&scan)
            .into_iter()
            .filter(|(_, l)| map.class_of(*l) == building)
            .filter_map(|(p, _)| {
                let q = m * Vector4::new(p[0], p[1], p[2], 1.0);
                cell(q.x, q.y)
            })
            .collect()
    };
    let (a, b) = (0, SCANS - 1);
    let here = cells_of(b, &Matrix4::identity());
    let overlap = |moved: &std::collections::HashSet<usize>| {
        let near = |i: usize| {
            let (r, c) = ((i / COLS) as i64, (i % COLS) as i64);
            (-1..=1).any(|dr| {
                (-1..=1).any(|dc| {
                    here.contains(
                        &(((r + dr) * COLS as i64) + c + dc)
                            .max(0)
                            .try_into()
                            .unwrap(),
                    )
                })
            })
        };
        moved.iter().filter(|&&i| near(i)).count() as f64 / moved.len().max(1) as f64
    };
    let right = velodyne_pose(&f.seq, b).try_inverse().unwrap() * velodyne_pose(&f.seq, a);
    let good = overlap(&cells_of(a, &right));
    // The same chain with the camera-frame poses taken as velodyne poses (Tr ignored).
    let tr = semgrid::simulate::mat34_to_4(&semgrid::simulate::CALIB_TR);
    let cam = |k: usize| tr * velodyne_pose(&f.seq, k) * tr.try_inverse().unwrap();
    let wrong = cam(b).try_inverse().unwrap() * cam(a);
    let bad = overlap(&cells_of(a, &wrong));
    println!(
        "building cells of scan {a} near scan {b}'s: right poses {good:.3}, camera poses {bad:.3}"
    );
    assert!(good > 0.9, "right pose chain: only {good:.3} overlap");
    assert!(
        bad < good - 0.3,
        "the wrong chain should not overlap as well: {bad:.3}"
    );
}
