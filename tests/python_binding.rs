//! The Python binding's tests (pytest, `gridpy/tests/`) run as part of `cargo test`: the module is
//! built fresh by `bash gridpy/build.sh` (`pip install ./gridpy` with the training environment's
//! pip, into `target/gridpy/site`), then tested in the training environment, which has NumPy,
//! pytest and hypothesis. Where that environment does not exist this prints a notice naming the
//! setup command and passes; under `CI=true` it fails instead.

use std::io::Write;
use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn python_binding_tests_pass() {
    let check = Command::new("bash")
        .arg(root().join("train/setup.sh"))
        .arg("--check")
        .output()
        .expect("bash must be available");
    if !check.status.success() {
        let msg = "the training environment does not exist: run `bash train/setup.sh` \
                   (once, ~3 GB from PyPI) to build and test the Python binding";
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
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "gridpy/tests",
        ])
        .env("SEMGRID_BIN", env!("CARGO_BIN_EXE_semgrid"))
        .current_dir(root())
        .status()
        .expect("train/python must start");
    assert!(status.success(), "pytest gridpy/tests failed: {status}");
}
