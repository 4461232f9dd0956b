//! The training package's own tests (pytest, `train/tests/`) run as part of `cargo test`, in the
//! training environment made by `bash train/setup.sh`. Where that environment does not exist
//! this prints a notice naming the setup command and passes; under `CI=true` it fails instead.

use std::io::Write;
use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn training_package_tests_pass() {
    let check = Command::new("bash")
        .arg(root().join("train/setup.sh"))
        .arg("--check")
        .output()
        .expect("bash must be available");
    if !check.status.success() {
        let msg = "the training environment does not exist: run `bash train/setup.sh` \
                   (once, ~3 GB from PyPI) to run the training package's tests";
        assert!(std::env::var("CI").as_deref() != Ok("true"), "{msg}");
        let _ = writeln!(std::io::stderr(), "NOTICE: {msg}");
        return;
    }
    // The on-the-fly loader (`train --points`) computes layers with the Python binding.
    let status = Command::new("bash")
        .arg(root().join("gridpy/build.sh"))
        .current_dir(root())
        .status()
        .expect("bash must start");
    assert!(status.success(), "bash gridpy/build.sh failed: {status}");
    let status = Command::new(root().join("train/python"))
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "train/tests",
        ])
        .env("SEMGRID_BIN", env!("CARGO_BIN_EXE_semgrid"))
        .current_dir(root())
        .status()
        .expect("train/python must start");
    assert!(status.success(), "pytest train/tests failed: {status}");
}
