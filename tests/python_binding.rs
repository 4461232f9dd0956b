//! The Python binding's tests (pytest, `gridpy/tests/`) run as part of `cargo test`: the module is
//! built fresh by `bash gridpy/build.sh` (`pip install ./gridpy` with the training environment's
//! pip, into `target/gridpy/site`), then tested in the training environment, which has NumPy,
//! pytest and hypothesis. Where that environment does not exist this prints a notice naming the
//! setup command and passes; under `CI=true` it fails instead.

#[path = "common/pytest.rs"]
mod pytest;

#[test]
fn python_binding_tests_pass() {
    pytest::run_suite(
        "gridpy/tests",
        env!("CARGO_BIN_EXE_semgrid"),
        "build and test the Python binding",
    );
}
