//! Runs the real `lbr-planner` binary for the CLI tests.

use std::process::Command;

/// Runs `lbr-planner` with `args`; exit code (-1 on a signal), stdout, stderr.
pub fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_lbr-planner"))
        .args(args)
        .output()
        .expect("run lbr-planner");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
