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
            "--target-dir",
        ])
        .arg(&target)
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo build --release of the rig binaries failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bin = target.join("release");
    for b in ["lbr-hil", "lbr-controller", "lbr-planner"] {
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

/// Hypervisor steal in one trial (ms) from which a session loss, a start-up that never reached
/// COMMANDING_ACTIVE or a stale-input fault is put down to the host. On this kind of VM the
/// rig measured 390–3780 ms of steal in single 20 s trials that lost their session; healthy
/// trials see tens of ms.
pub const HOST_STALL_STEAL_MS: u64 = 200;

/// Whether a trial's `failure` is one a starved VM produces (the FRI session lost, a start-up
/// timeout, or the controller's stale-input fault, code 106 in the supervisor word
/// `0x806a….`) and the rig measured at least [`HOST_STALL_STEAL_MS`] of hypervisor steal in
/// it. Every thread stalls together then, the mock robot's and the controller's alike, and
/// the robot's quality check ends commanding as a real robot would: the trial tested the host,
/// not the software. Tests run such a trial once more; any other failure, or the same failure
/// without steal, fails the test.
pub fn lost_to_host_stall(failure: &str, host_steal_ms: Option<u64>) -> bool {
    let stall_kind = failure.contains("session lost")
        || failure.contains("start-up timeout")
        || failure.contains("0x806a");
    stall_kind && host_steal_ms.is_some_and(|ms| ms >= HOST_STALL_STEAL_MS)
}

/// How often an end-to-end test runs a trial that was lost to a host stall
/// ([`lost_to_host_stall`]) before it gives up.
pub const HOST_STALL_ATTEMPTS: usize = 3;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_stall_failures_with_steal_count_as_host_stalls() {
        let lost = "FRI session lost: MonitoringWait (Some(Quality))";
        assert!(lost_to_host_stall(lost, Some(390)));
        assert!(!lost_to_host_stall(lost, Some(40)));
        assert!(!lost_to_host_stall(lost, None));
        assert!(lost_to_host_stall(
            "start-up timeout after 20 s: session MonitoringReady",
            Some(3780)
        ));
        assert!(lost_to_host_stall(
            "controller fault (supervisor flags 0x806a0040): it holds, damped",
            Some(520)
        ));
        assert!(!lost_to_host_stall(
            "controller fault (supervisor flags 0x80680010): it holds, damped",
            Some(520)
        ));
        assert!(!lost_to_host_stall(
            "grasp failed: 5 attempts closed on nothing",
            Some(5000)
        ));
    }
}
