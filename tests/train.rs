//! The training package's own tests (pytest, `train/tests/`) run as part of `cargo test`, in the
//! training environment made by `bash train/setup.sh`, with the Python binding built first (the
//! loader from raw scans uses it). Where that environment does not exist this prints a notice
//! naming the setup command and passes; under `CI=true` it fails instead.

#[path = "common/pytest.rs"]
mod pytest;

#[test]
fn training_package_tests_pass() {
    pytest::run_suite(
        "train/tests",
        env!("CARGO_BIN_EXE_semgrid"),
        "run the training package's tests",
    );
}
