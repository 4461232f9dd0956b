//! Polar against exact on realistic scans, through semgrid's mapper: synthetic HDL-64E scans (always) and the real KITTI
//! and RELLIS-3D scans in `../shared/data` (skipped with a notice where that folder is absent, a
//! failure under `CI=true`). The tolerances are the ones docs/accuracy.md states, and its
//! accuracy table is checked against the figures computed here.

use gridcore::{MapperConfig, Mode, StridedPoints};
use semgrid::accuracy::{polar_error, PolarError};
use semgrid::mapper::{build_lut, Mapper, SharedLut};
use std::path::PathBuf;
use std::sync::OnceLock;

/// The polar table, built once for all tests of this binary.
fn lut() -> SharedLut {
    static LUT: OnceLock<SharedLut> = OnceLock::new();
    LUT.get_or_init(|| build_lut(gridcore::PolarConfig::default()).expect("lut"))
        .clone()
}

/// semgrid's mapper in `mode`, sharing the one table.
fn mapper(mode: Mode) -> Mapper {
    Mapper::with_lut(
        mode,
        MapperConfig::default(),
        (mode == Mode::Polar).then(lut),
    )
    .expect("mapper")
}

/// Tolerances stated in docs/accuracy.md (the design targets: L1 <= 10 %, masks >= 98 %, >= half of the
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
    let mut exact = mapper(Mode::Exact);
    let mut polar = mapper(Mode::Polar);
    exact.compute(&sp).unwrap();
    polar.compute(&sp).unwrap();
    polar_error(&exact.layers(), &polar.layers())
}

fn synthetic_errors() -> Vec<PolarError> {
    let cfg = semgrid::simulate::SimConfig {
        scans: 20,
        seed: 7,
        ..Default::default()
    };
    [0, 10, 19]
        .iter()
        .map(|&k| compare(&semgrid::simulate::generate_scan(&cfg, k).0))
        .collect()
}

#[test]
fn polar_is_close_to_exact_on_synthetic_scans() {
    for (k, e) in [0, 10, 19].iter().zip(synthetic_errors()) {
        check(&format!("synthetic seed 7 scan {k}"), &e);
    }
}

/// `lo-hi` of `values` printed with `decimals`, or one value when both print alike.
fn range(values: &[f64], scale: f64, decimals: usize) -> String {
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min) * scale;
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max) * scale;
    let (a, b) = (format!("{lo:.decimals$}"), format!("{hi:.decimals$}"));
    if a == b {
        a
    } else {
        format!("{a}-{b}")
    }
}

/// The accuracy table row (docs/accuracy.md) for these errors: L1 and mask agreement in % with 2
/// decimals, p50 in mm with 1, p99 in m with 2, within 2 cm in % with 1.
fn table_row(name: &str, errors: &[PolarError]) -> String {
    let pick = |f: fn(&PolarError) -> f64| errors.iter().map(f).collect::<Vec<f64>>();
    format!(
        "| {name} | {} % | {} % | {} mm / {} m | {} % |",
        range(&pick(|e| e.observability_l1), 100.0, 2),
        range(&pick(|e| e.mask_agreement), 100.0, 2),
        range(&pick(|e| e.min_height_p50), 1000.0, 1),
        range(&pick(|e| e.min_height_p99), 1.0, 2),
        range(&pick(|e| e.min_height_within_2cm), 100.0, 1),
    )
}

fn accuracy_doc() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/accuracy.md")).unwrap()
}

fn shared_missing(what: &str) {
    // CI always has the shared data: there a missing folder is a failure.
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "../shared/data/{what} not found (CI=true)"
    );
    // Straight to stderr: libtest captures only the print macros, and this must be seen.
    use std::io::Write;
    let _ = writeln!(
        std::io::stderr(),
        "NOTICE: ../shared/data/{what} not found; skipping its polar accuracy checks"
    );
}

/// The RELLIS-3D Ouster scan, if this checkout has the shared data beside it.
fn shared_rellis_scan() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/rellis3d-00000-000104/sequences/00000/velodyne/000104.bin");
    p.exists().then_some(p)
}

#[test]
fn the_documented_accuracy_table_is_what_these_scans_give() {
    let doc = accuracy_doc();
    let mut rows = vec![table_row(
        "synthetic HDL-64E (seed 7, scans 0, 10, 19)",
        &synthetic_errors(),
    )];
    match shared_kitti_scans() {
        Some(scans) => {
            let errors: Vec<PolarError> = scans
                .iter()
                .map(|p| compare(&semgrid::io::read_scan_bytes(p).unwrap()))
                .collect();
            rows.push(table_row(
                &format!("real KITTI HDL-64E, {} scans", errors.len()),
                &errors,
            ));
        }
        None => shared_missing("kitti-velodyne-unlabelled-6frames"),
    }
    match shared_rellis_scan() {
        Some(p) => {
            let e = compare(&semgrid::io::read_scan_bytes(&p).unwrap());
            // Its 53,364 no-return points at the origin are finite: they count, with no ray.
            check("RELLIS-3D 000104", &e);
            rows.push(table_row("real RELLIS-3D Ouster OS1-64, 1 scan", &[e]));
        }
        None => shared_missing("rellis3d-00000-000104"),
    }
    for row in rows {
        assert!(
            doc.lines().any(|l| l == row),
            "docs/accuracy.md's accuracy table lacks the row these scans give:\n{row}"
        );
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
        return shared_missing("kitti-velodyne-unlabelled-6frames");
    };
    for path in scans {
        let bytes = semgrid::io::read_scan_bytes(&path).unwrap();
        check(&path.display().to_string(), &compare(&bytes));
    }
}

/// semgrid's rayon path (`Mapper::compute_parallel`, what `semgrid bench layers --threads N`
/// runs) gives the single-threaded layers bit for bit on a realistic scan, in both modes: from
/// a thread outside any pool (it works beside the global pool) and from within a pool's worker.
#[test]
fn rayon_parts_equal_the_single_threaded_call_on_a_simulated_scan() {
    let cfg = semgrid::simulate::SimConfig::default();
    let (bytes, _) = semgrid::simulate::generate_scan(&cfg, 3);
    let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
    let bits = |m: &Mapper| {
        m.layers()
            .as_slice()
            .iter()
            .map(|v| v.to_bits())
            .collect::<Vec<_>>()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    for mode in [Mode::Exact, Mode::Polar] {
        let mut m = mapper(mode);
        let stats = m.compute(&points).unwrap();
        let want = bits(&m);
        for parts in [2, 3, 7] {
            assert_eq!(m.compute_parallel(&points, parts).unwrap(), stats);
            assert!(bits(&m) == want, "{mode:?}, {parts} parts on rayon");
            let in_pool = pool.install(|| m.compute_parallel(&points, parts)).unwrap();
            assert_eq!(in_pool, stats);
            assert!(bits(&m) == want, "{mode:?}, {parts} parts in a pool");
        }
    }
}

/// `n` points (KITTI layout) in runs of 37 to nearly the same azimuth (a few 1e-5 rad apart),
/// at 2 to 41.6 m (some beyond the grid's edge), going down, level and up: along the axes, on
/// the diagonals and between them; and a run of points in fives at one place each, whose
/// rays pass exactly through many cell corners (found by search: the sensor is not at a cell
/// centre to the last bit, so the diagonals miss the corners).
fn bundles(n: usize) -> Vec<u8> {
    let directions = [0.0f64, 45.0, 30.0, 90.0, -135.0, 180.0, 12.5, -60.0];
    let corners = [
        (30.0f32, -30.0f32),
        (-13.0, 39.0),
        (-25.0, 5.0),
        (-8.0, -24.0),
    ];
    kitti_bytes((0..n).map(|k| {
        let run = (k / 37) % (directions.len() + 1);
        let (x, y) = match directions.get(run) {
            Some(degrees) => {
                let r = 2.0 + (k % 37) as f64 * 1.1;
                let a = degrees.to_radians() + (k % 5) as f64 * 1e-5 * f64::from(k % 3 != 0);
                ((r * a.cos()) as f32, (r * a.sin()) as f32)
            }
            None => corners[(k % 37 / 5) % corners.len()],
        };
        let z = [-1.5f32, 0.7, -0.0, 0.0, -3.0e-3, 2.0][k % 6];
        [x, y, z, 0.5]
    }))
}

/// Points (x, y, z, intensity) as a KITTI `.bin` scan's bytes.
fn kitti_bytes(points: impl IntoIterator<Item = [f32; 4]>) -> Vec<u8> {
    points
        .into_iter()
        .flatten()
        .flat_map(f32::to_ne_bytes)
        .collect()
}

/// gridcore's AVX2 copy of both modes (what semgrid's mapper and the C ABI run on a CPU with
/// AVX2) gives the baseline code's five layers bit for bit, scan after scan in one mapper
/// each (so the reset of the previous scan's cells is compared too): on simulated scans, the
/// shared real scans, a scan of awkward points (non-finite, outside the grid, at the
/// origin, -0.0 intensities, on cell borders) and scans of rays in bundles; exact mode also
/// with a height offset.
#[cfg(target_arch = "x86_64")]
#[test]
fn the_avx2_copy_gives_the_baseline_bits() {
    let cpu_has = [
        std::is_x86_feature_detected!("avx2"),
        std::is_x86_feature_detected!("fma"),
        std::is_x86_feature_detected!("bmi1"),
        std::is_x86_feature_detected!("bmi2"),
        std::is_x86_feature_detected!("lzcnt"),
        std::is_x86_feature_detected!("popcnt"),
    ];
    if cpu_has.contains(&false) {
        // CI's machines have AVX2: there the copy must be checked.
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true on a CPU without {}: the AVX2 copy is unchecked",
            gridcore::isa::AVX2_FEATURES
        );
        use std::io::Write;
        let _ = writeln!(
            std::io::stderr(),
            "NOTICE: this CPU lacks one of {}; gridcore's AVX2 copy is not checked",
            gridcore::isa::AVX2_FEATURES
        );
        return;
    }
    let cfg = semgrid::simulate::SimConfig {
        scans: 4,
        seed: 9,
        ..Default::default()
    };
    let mut scans: Vec<(String, Vec<u8>)> = (0..4)
        .map(|k| {
            let bytes = semgrid::simulate::generate_scan(&cfg, k).0;
            (format!("simulated scan {k}"), bytes)
        })
        .collect();
    let (x0, y0) = (-50.05f32, 25.05f32);
    let awkward = kitti_bytes(
        [
            (f32::NAN, 1.0, 0.0, 0.5),
            (1.0, f32::INFINITY, 0.0, 0.5),
            (2.0, 1.0, f32::NEG_INFINITY, 0.5),
            (0.0, 0.0, 0.0, 0.3),
            (0.0, 0.0, -1.5, 0.3),
            (3.0, 2.0, -1.0, -0.0),
            (3.0, 2.0, -1.2, -0.0),
            (x0, y0, -1.0, 0.1),
            (-x0, -y0, -1.0, 0.2),
            (200.0, -3.0, 2.0, 1.0),
            (1e30, 1e30, 1e30, 1.0),
            (0.05, -0.05, 10.0, f32::NAN),
            (-12.34, 7.25, -1.73, 0.0),
        ]
        .map(|(x, y, z, i)| [x, y, z, i]),
    );
    scans.push(("awkward points".into(), awkward));
    // Exact mode's AVX2 copy walks neighbouring rays side by side while they cross the same
    // cells: bundles of them, some lengths ending a group part-filled.
    for n in [602, 751, 1000] {
        scans.push((format!("{n} points in bundles"), bundles(n)));
    }
    // Groups of two, three and six rays with nothing else in the scan (the lanes beyond a
    // group's rays must not count), and four rays to one point through many cell corners.
    let (a, b, c) = ((10.0, 3.0, -1.5), (10.01, 3.0, -1.4), (10.02, 3.01, -1.6));
    let corner = |z: f32| (30.0f32, -30.0f32, z);
    for (name, points) in [
        ("two rays", vec![a, b]),
        ("three rays", vec![a, b, c]),
        (
            "six rays",
            vec![
                a,
                b,
                c,
                (-8.0, -24.0, -1.0),
                (-8.0, -24.0, 1.0),
                (-8.0, -24.0, -2.0),
            ],
        ),
        (
            "four rays through corners",
            [-1.5, -1.0, 0.5, 2.0].map(corner).to_vec(),
        ),
    ] {
        let bytes = kitti_bytes(points.into_iter().map(|(x, y, z)| [x, y, z, 0.5]));
        scans.push((name.into(), bytes));
    }
    let mut real = shared_kitti_scans().unwrap_or_else(|| {
        shared_missing("kitti-velodyne-unlabelled-6frames");
        Vec::new()
    });
    match shared_rellis_scan() {
        Some(p) => real.push(p),
        None => shared_missing("rellis3d-00000-000104"),
    }
    for p in real {
        let bytes = semgrid::io::read_scan_bytes(&p).unwrap();
        scans.push((p.display().to_string(), bytes));
    }
    scans.push(("simulated scan 0 again".into(), scans[0].1.clone()));
    let offset = MapperConfig::default().with_height_offset(1.73);
    for (mode, config) in [
        (Mode::Polar, MapperConfig::default()),
        (Mode::Exact, MapperConfig::default()),
        (Mode::Exact, offset),
    ] {
        let owned = || match mode {
            Mode::Polar => gridcore::OwnedMapper::with_lut(config, lut()),
            Mode::Exact => gridcore::OwnedMapper::new(Mode::Exact, config),
        };
        let (mut base, mut avx2) = (owned().unwrap(), owned().unwrap());
        for (name, bytes) in &scans {
            let points = StridedPoints::from_kitti_bytes(bytes).unwrap();
            let want = base.compute(&points).unwrap();
            // SAFETY: the CPU has every target feature of the copy (checked above).
            let got = unsafe { avx2.compute_avx2(&points) }.unwrap();
            let offset = config.height_offset_m;
            assert_eq!(got, want, "{mode:?}, offset {offset}, {name}: statistics");
            let (a, b) = (base.layers(), avx2.layers());
            let differ = a
                .as_slice()
                .iter()
                .zip(b.as_slice())
                .filter(|(x, y)| x.to_bits() != y.to_bits())
                .count();
            assert_eq!(
                differ, 0,
                "{mode:?}, offset {offset}, {name}: {differ} values differ"
            );
        }
    }
}
