//! Polar against exact on realistic scans: synthetic HDL-64E scans (always) and the real KITTI
//! scans in `../shared/data` (skipped with a notice where that folder is absent, a failure
//! under `CI=true`). The tolerances are the ones the README states.

use gridcore::{Mode, StridedPoints};
use semgrid::accuracy::{polar_error, PolarError};
use std::path::PathBuf;

/// Tolerances stated in the README (DESIGN targets: L1 <= 10 %, masks >= 98 %, >= half of the
/// co-observed cells within 2 cm).
fn check(name: &str, e: &PolarError) {
    println!("{name}: {e:?}");
    assert!(
        e.observability_l1 <= 0.06,
        "{name}: observability L1 {:.4} > 0.06",
        e.observability_l1
    );
    assert!(
        e.mask_agreement >= 0.98,
        "{name}: mask agreement {:.4} < 0.98",
        e.mask_agreement
    );
    assert!(
        e.min_height_within_2cm >= 0.75,
        "{name}: only {:.3} within 2 cm",
        e.min_height_within_2cm
    );
    assert!(
        e.min_height_p50 <= 0.01,
        "{name}: min height p50 {:.4} m > 0.01",
        e.min_height_p50
    );
    assert!(
        e.min_height_p99 <= 2.0,
        "{name}: min height p99 {:.3} m > 2.0",
        e.min_height_p99
    );
}

fn compare(bytes: &[u8]) -> PolarError {
    let sp = StridedPoints::from_kitti_bytes(bytes).unwrap();
    let mut exact = super::mapper(Mode::Exact, 0.0);
    let mut polar = super::mapper(Mode::Polar, 0.0);
    exact.compute(&sp).unwrap();
    polar.compute(&sp).unwrap();
    polar_error(&exact.layers(), &polar.layers())
}

#[test]
fn polar_is_close_to_exact_on_synthetic_scans() {
    let cfg = semgrid::simulate::SimConfig {
        scans: 20,
        seed: 7,
        ..Default::default()
    };
    for k in [0, 10, 19] {
        let (bin, _) = semgrid::simulate::generate_scan(&cfg, k);
        check(&format!("synthetic seed 7 scan {k}"), &compare(&bin));
    }
}

/// The shared real KITTI scans (`.bin` files only), if this checkout has them beside it.
pub fn shared_kitti_scans() -> Option<Vec<PathBuf>> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/kitti-velodyne-unlabelled-6frames/sequences/unknown/velodyne");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "bin"))
        .collect();
    v.sort();
    (!v.is_empty()).then_some(v)
}

#[test]
fn polar_is_close_to_exact_on_real_kitti_scans() {
    let Some(scans) = shared_kitti_scans() else {
        // CI always has the shared data: there a missing folder is a failure.
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "../shared/data/kitti-velodyne-unlabelled-6frames not found (CI=true)"
        );
        // Straight to stderr: libtest captures only the print macros, and this must be seen.
        use std::io::Write;
        let _ = writeln!(
            std::io::stderr(),
            "NOTICE: ../shared/data not found; skipping the real-KITTI polar tolerance test"
        );
        return;
    };
    for path in scans {
        let bytes = semgrid::io::read_scan_bytes(&path).unwrap();
        check(&path.display().to_string(), &compare(&bytes));
    }
}
