//! End-to-end test helpers (the tests live in `tests/tests/`).
//!
//! The end-to-end tests start the real `lbr-hil`, `lbr-controller` and `lbr-planner` binaries.
//! Cargo only builds the binaries of the package under test (`CARGO_BIN_EXE_*` is per package),
//! so [`release_binaries`] runs `cargo build --release` for the three packages into the same
//! target folder as the test itself: a no-op when `make` or an earlier test already built them,
//! and always the binaries of the current sources otherwise. Release, because the controller
//! and the mock robot run a 1 kHz loop that a debug build does not keep up with reliably.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The target folder of this test run: the test executable lives in
/// `<target>/<profile>/deps/`.
pub fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.ancestors()
        .nth(3)
        .map(Path::to_path_buf)
        .expect("test executable is inside <target>/<profile>/deps/")
}

/// Repository root (the workspace of this crate).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .expect("tests/ sits in the workspace root")
}

/// Runs `<exe> <sub> <args…> --json` from the repository root on the rig binaries in `bin` with
/// the shipped configuration, its reports in `out_dir`: the output, its stderr, and its stdout
/// as JSON. Panics with the stderr when stdout is not JSON.
pub fn run_hil_json(
    exe: &Path,
    sub: &str,
    args: &[&str],
    bin: &Path,
    out_dir: &Path,
) -> (Output, String, serde_json::Value) {
    let out = Command::new(exe)
        .current_dir(repo_root())
        .arg(sub)
        .args(args)
        .arg("--json")
        .arg("--out")
        .arg(out_dir)
        .arg("--bin-dir")
        .arg(bin)
        .arg("--config-dir")
        .arg(repo_root().join("config"))
        .output()
        .expect("lbr-hil runs");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let json: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{sub} JSON does not parse ({e}); stderr:\n{stderr}"));
    (out, stderr, json)
}

/// Builds the three rig binaries in release into [`target_dir`] and returns
/// `<target>/release`. Panics with cargo's output if the build fails.
pub fn release_binaries() -> PathBuf {
    build_release(&[], &["lbr-hil", "lbr-controller", "lbr-planner"])
}

/// `cargo build --release` of the three rig packages plus `extra` arguments (more packages,
/// features) into [`target_dir`]; checks that every binary in `expect` is there and returns
/// `<target>/release`. Panics with cargo's output if the build fails.
pub fn build_release(extra: &[&str], expect: &[&str]) -> PathBuf {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let target = target_dir();
    let out = Command::new(cargo)
        .current_dir(repo_root())
        .args([
            "build",
            "--release",
            "-p",
            "lbrgrasp-controller",
            "-p",
            "lbrgrasp-planner",
            "-p",
            "lbrgrasp-hil",
        ])
        .args(extra)
        .arg("--target-dir")
        .arg(&target)
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo build --release of the rig binaries failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bin = target.join("release");
    for b in expect {
        assert!(
            bin.join(b).is_file(),
            "{} missing after the build",
            bin.join(b).display()
        );
    }
    bin
}

/// Copies the shipped `config/*.toml` into `<dir>/config` (created) and returns that folder, for
/// a test that runs the rig with one setting changed.
pub fn config_copy(dir: &Path) -> PathBuf {
    let config = dir.join("config");
    std::fs::create_dir_all(&config).expect("test config folder");
    for entry in std::fs::read_dir(repo_root().join("config")).expect("config folder") {
        let path = entry.expect("config entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            let name = path.file_name().expect("file name");
            std::fs::copy(&path, config.join(name)).expect("copy config");
        }
    }
    config
}

/// The short campaign of the end-to-end tests: the campaign's trials 3–5 (green block moved
/// once, plier at rest, scissors on the conveyor), seed 1, 60 s per trial; the caller adds the
/// clock.
pub const SHORT_CAMPAIGN: [&str; 8] = [
    "--first",
    "3",
    "--trials",
    "3",
    "--seed",
    "1",
    "--timeout-s",
    "60",
];
