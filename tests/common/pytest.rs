//! Running a pytest suite in the training environment (`bash train/setup.sh`) with the Python
//! binding built for this checkout (`bash gridpy/build.sh`), as `cargo test` does for
//! `train/tests/` and `gridpy/tests/`.

use std::io::Write;
use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `pytest -q <suite>` (a folder relative to the repository root) with `SEMGRID_BIN` set to
/// `semgrid`, after building the binding. Where the training environment does not exist it
/// prints a notice naming the setup command (`why`: what the environment is for) and returns;
/// under `CI=true` it fails instead.
pub fn run_suite(suite: &str, semgrid: &str, why: &str) {
    let check = Command::new("bash")
        .arg(root().join("train/setup.sh"))
        .arg("--check")
        .output()
        .expect("bash must be available");
    if !check.status.success() {
        let msg = format!(
            "the training environment does not exist: run `bash train/setup.sh` (once, ~3 GB \
             from PyPI) to {why}"
        );
        assert!(std::env::var("CI").as_deref() != Ok("true"), "{msg}");
        let _ = writeln!(std::io::stderr(), "NOTICE: {msg}");
        return;
    }
    let status = Command::new("bash")
        .arg(root().join("gridpy/build.sh"))
        .current_dir(root())
        .status()
        .expect("bash must start");
    assert!(status.success(), "bash gridpy/build.sh failed: {status}");
    let status = Command::new(root().join("train/python"))
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", suite])
        .env("SEMGRID_BIN", semgrid)
        .current_dir(root())
        .status()
        .expect("train/python must start");
    assert!(status.success(), "pytest {suite} failed: {status}");
}
