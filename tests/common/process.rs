//! Running the tools the tests drive (`semgrid`, cmake, the examples, Python).

use std::process::Command;

/// Runs `cmd` to completion and returns its stdout and stderr together; panics naming `what`
/// when it cannot start or fails.
pub fn run(cmd: &mut Command, what: &str) -> String {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot start: {e}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{text}",
        out.status
    );
    text
}
