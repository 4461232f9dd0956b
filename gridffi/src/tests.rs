//! Tests of the ABI from Rust: constants, the header, statuses, handles, threads.

use super::*;
use gridcore::{Layer, CELLS, LAYERS_LEN};
use std::ffi::c_char;

#[test]
fn constants_match_the_core() {
    assert_eq!(GRIDCORE_CELLS, CELLS);
    assert_eq!(GRIDCORE_ROWS * GRIDCORE_COLS, CELLS);
    assert_eq!(GRIDCORE_LAYERS as usize, gridcore::LAYER_COUNT);
    assert_eq!(GRIDCORE_UNLABELED, gridcore::UNLABELED);
}

#[test]
fn version_macros_match_cargo_toml() {
    let v = format!("{GRIDCORE_VERSION_MAJOR}.{GRIDCORE_VERSION_MINOR}.{GRIDCORE_VERSION_PATCH}");
    assert_eq!(v, env!("CARGO_PKG_VERSION"));
    let header = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../include/gridcore.h"
    ))
    .unwrap();
    for (name, value) in [
        ("GRIDCORE_VERSION_MAJOR", env!("CARGO_PKG_VERSION_MAJOR")),
        ("GRIDCORE_VERSION_MINOR", env!("CARGO_PKG_VERSION_MINOR")),
        ("GRIDCORE_VERSION_PATCH", env!("CARGO_PKG_VERSION_PATCH")),
    ] {
        assert!(
            header.contains(&format!("#define {name} {value}\n")),
            "{name} in include/gridcore.h is not {value}"
        );
    }
}

#[test]
fn the_committed_header_is_what_cbindgen_generates() {
    // Into a temporary file and compared here: `cbindgen --verify` rewrites the file it
    // checks, so a second run would pass on the header the first one regenerated.
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let fresh = std::env::temp_dir().join(format!("gridcore-{}.h", std::process::id()));
    let out = std::process::Command::new("cbindgen")
        .current_dir(root)
        .args([
            "--config",
            "gridffi/cbindgen.toml",
            "--crate",
            "gridffi",
            "--quiet",
        ])
        .arg("--output")
        .arg(&fresh)
        .output();
    match out {
        Err(_) => {
            use std::io::Write;
            assert!(
                std::env::var("CI").as_deref() != Ok("true"),
                "cbindgen not installed (CI=true: every dependency must be there)"
            );
            let _ = writeln!(
                std::io::stderr(),
                "NOTICE: cbindgen not installed; header check skipped (apt-get install cbindgen)"
            );
        }
        Ok(o) => {
            assert!(
                o.status.success(),
                "cbindgen failed:\n{}",
                String::from_utf8_lossy(&o.stderr)
            );
            let generated = std::fs::read(&fresh).unwrap();
            let _ = std::fs::remove_file(&fresh);
            let committed = std::fs::read(format!("{root}/include/gridcore.h")).unwrap();
            assert!(
                generated == committed,
                "include/gridcore.h differs from a fresh cbindgen run; regenerate it:\n  cbindgen --config gridffi/cbindgen.toml --crate gridffi --output include/gridcore.h"
            );
        }
    }
}

#[test]
fn status_messages_fit_and_truncate() {
    let mut buf = [0 as c_char; 64];
    let mut n = 0usize;
    // SAFETY: buf is 64 writable bytes, n is writable.
    let s = unsafe { gridcore_status_message(1, buf.as_mut_ptr(), buf.len(), &mut n) };
    assert_eq!(s, gridcore_status::Ok);
    assert_eq!(n, gridcore_status::NullParameter.message().len());
    // SAFETY: as above, with a 5-byte prefix of buf.
    let s = unsafe { gridcore_status_message(1, buf.as_mut_ptr(), 5, &mut n) };
    assert_eq!((s, n, buf[4]), (gridcore_status::BufferTooSmall, 4, 0));
}

const KITTI: [usize; 5] = [16, 0, 4, 8, 12];

fn scan() -> Vec<u8> {
    [3.0f32, 0.0, -1.0, 0.5, -10.0, 20.0, 1.0, 0.1]
        .iter()
        .flat_map(|v| v.to_ne_bytes())
        .collect()
}

fn compute(m: *mut gridcore_mapper, bytes: &[u8], count: usize) -> gridcore_status {
    let [s, x, y, z, i] = KITTI;
    let mut stats = gridcore_stats::default();
    // SAFETY: bytes holds count KITTI records; stats is writable.
    unsafe { gridcore_mapper_compute(m, bytes.as_ptr(), count, s, x, y, z, i, &mut stats) }
}

fn new_exact() -> *mut gridcore_mapper {
    let mut m = std::ptr::null_mut();
    // SAFETY: m is writable.
    assert_eq!(
        unsafe { gridcore_mapper_new(GRIDCORE_MODE_EXACT, 0.0, &mut m) },
        gridcore_status::Ok
    );
    m
}

#[test]
fn a_stale_handle_never_reaches_a_newer_mapper() {
    let bytes = scan();
    let a = new_exact();
    gridcore_mapper_free(a);
    let b = new_exact();
    assert_ne!(a, b, "a freed token is never handed out again");
    assert_eq!(compute(a, &bytes, 2), gridcore_status::InvalidHandle);
    assert_eq!(compute(b, &bytes, 1), gridcore_status::Ok);
    gridcore_mapper_free(a);
    let mut stats = gridcore_stats::default();
    // SAFETY: stats is writable.
    assert_eq!(
        unsafe { gridcore_mapper_stats(b, &mut stats) },
        gridcore_status::Ok,
        "a double free of a must leave b alive"
    );
    assert_eq!(stats.points, 1);
    gridcore_mapper_free(b);
}

#[test]
fn free_while_another_thread_computes_is_sound() {
    let bytes = scan();
    let m = new_exact();
    let token = m.addr();
    let worker = std::thread::spawn(move || {
        let bytes = scan();
        let m = std::ptr::without_provenance_mut::<gridcore_mapper>(token);
        let mut results = Vec::new();
        for _ in 0..20 {
            results.push(compute(m, &bytes, 2));
        }
        results
    });
    assert_eq!(compute(m, &bytes, 2), gridcore_status::Ok);
    gridcore_mapper_free(m);
    let results = worker.join().unwrap();
    // Every call either ran on the live mapper or saw the freed handle; once freed, always.
    let first_stale = results
        .iter()
        .position(|s| *s == gridcore_status::InvalidHandle)
        .unwrap_or(results.len());
    assert!(results[..first_stale]
        .iter()
        .all(|s| *s == gridcore_status::Ok));
    assert!(results[first_stale..]
        .iter()
        .all(|s| *s == gridcore_status::InvalidHandle));
}

#[test]
fn a_shared_table_gives_the_layers_of_an_own_table() {
    let bytes = scan();
    let mut table = std::ptr::null_mut();
    let (mut shared, mut own) = (std::ptr::null_mut(), std::ptr::null_mut());
    // SAFETY: all outputs are writable.
    unsafe {
        assert_eq!(gridcore_polar_table_new(&mut table), gridcore_status::Ok);
        assert_eq!(
            gridcore_mapper_new_polar(table, 0.5, &mut shared),
            gridcore_status::Ok
        );
        assert_eq!(
            gridcore_mapper_new(GRIDCORE_MODE_POLAR, 0.5, &mut own),
            gridcore_status::Ok
        );
    }
    gridcore_polar_table_free(table);
    let mut layers = [vec![0f32; LAYERS_LEN], vec![1f32; LAYERS_LEN]];
    for (m, out) in [shared, own].into_iter().zip(layers.iter_mut()) {
        assert_eq!(compute(m, &bytes, 2), gridcore_status::Ok);
        let mut n = 0;
        // SAFETY: out holds LAYERS_LEN floats; n is writable.
        let s = unsafe { gridcore_mapper_layers(m, out.as_mut_ptr(), out.len(), &mut n) };
        assert_eq!((s, n), (gridcore_status::Ok, LAYERS_LEN));
        gridcore_mapper_free(m);
    }
    let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
    assert!(bits(&layers[0]) == bits(&layers[1]));
    let obs = &layers[0][Layer::Observability.offset()..][..CELLS];
    assert!(obs.iter().sum::<f32>() > 0.0);
}

#[test]
fn every_status_has_its_own_message() {
    let mut seen = std::collections::HashSet::new();
    for s in gridcore_status::ALL {
        assert!(seen.insert(s.message()), "{s:?}");
    }
    assert_eq!(
        gridcore_status::ALL.len(),
        gridcore_status::Inference as usize + 1
    );
}
