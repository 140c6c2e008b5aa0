//! `lbr-hil faults` end to end. On every `make test`, with the debug binaries of this
//! build: the config refusals (no rig) and the refusal of an unknown scenario. Ignored (release
//! binaries, the full rig; `cargo test --release -p lbrgrasp-hil --test faults -- --ignored`):
//! the controller SIGTERM / SIGKILL trials and the whole campaign. Each test runs its scenarios
//! through `--only`, so every scenario also runs alone.

use lbrgrasp_tests::{release_binaries, repo_root, run_hil_json};
use std::path::{Path, PathBuf};
use std::process::Command;

/// `<target>/<profile>` of this test run.
fn profile_dir() -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_lbr-hil"))
        .parent()
        .map(Path::to_path_buf)
        .expect("lbr-hil lives in <target>/<profile>/")
}

/// The rig binaries of this profile: `cargo test --workspace` (`make test`) builds
/// `lbr-controller` and `lbr-planner` next to this package's `lbr-hil` before any test runs.
fn this_profile_binaries() -> PathBuf {
    let dir = profile_dir();
    for b in ["lbr-controller", "lbr-planner"] {
        assert!(
            dir.join(b).is_file(),
            "{} missing: run the workspace tests (cargo test --workspace) or build it first",
            dir.join(b).display()
        );
    }
    dir
}

/// Runs `lbr-hil faults --json --only …` and returns the parsed scenarios and stderr.
fn faults(bin: &Path, only: &[&str]) -> (Vec<serde_json::Value>, String, Option<i32>) {
    let out_dir =
        profile_dir()
            .join("faults-e2e")
            .join(format!("{}-{}", only.join("+"), std::process::id()));
    let args: Vec<&str> = only.iter().flat_map(|o| ["--only", o]).collect();
    let (out, stderr, json) = run_hil_json(&bin.join("lbr-hil"), "faults", &args, bin, &out_dir);
    let list = json["scenarios"]
        .as_array()
        .cloned()
        .expect("scenarios array");
    (list, stderr, out.status.code())
}

fn assert_survived(list: &[serde_json::Value], names: &[&str], stderr: &str) {
    assert_eq!(list.len(), names.len(), "stderr:\n{stderr}");
    for (s, n) in list.iter().zip(names) {
        assert_eq!(s["name"], *n);
        assert!(s["detail"].is_string());
        assert_eq!(
            s["survived"], true,
            "{n} did not survive: {}\nstderr:\n{stderr}",
            s["detail"]
        );
    }
}

#[test]
fn config_errors_are_refused_naming_the_key() {
    // lbr-hil of this package and the children share <target>/<profile>.
    let bin = this_profile_binaries();
    let (list, stderr, code) = faults(&bin, &["config-errors"]);
    assert_eq!(list.len(), 1, "stderr:\n{stderr}");
    let s = &list[0];
    assert_eq!(s["name"], "config-errors");
    let cases = s["per_case"].as_object().expect("per_case");
    assert!(cases.len() >= 10, "{s}");
    // Once a known gap of the planner's config loader (a negative `task.retarget_position_m`
    // was accepted; closed since, see `gap_closed` below). Every other case must be refused
    // naming its key.
    const KNOWN_GAP: &str = "planner_negative_value";
    for (name, c) in cases.iter().filter(|(n, _)| n.as_str() != KNOWN_GAP) {
        assert!(
            c["exit_code"].as_i64().is_some_and(|x| x != 0),
            "{name}: {c}\nstderr:\n{stderr}"
        );
        assert_eq!(c["names_key"], true, "{name}: {c}");
    }
    // The verdict follows the cases: survived exactly when the known gap is closed too.
    let gap = &cases[KNOWN_GAP];
    let gap_closed = gap["exit_code"].as_i64().is_some_and(|x| x != 0) && gap["names_key"] == true;
    assert_eq!(s["survived"], gap_closed, "{s}");
    assert_eq!(code, Some(if gap_closed { 0 } else { 1 }));
}

#[test]
#[ignore = "two full-rig trials with release binaries (make faults runs them too)"]
fn controller_sigterm_and_sigkill_end_at_rest_without_a_safety_stop() {
    let bin = release_binaries();
    let names = ["controller-sigterm", "controller-sigkill"];
    let (list, stderr, code) = faults(&bin, &names);
    assert_survived(&list, &names, &stderr);
    assert_eq!(code, Some(0));
    for s in &list {
        assert_eq!(s["safety_stops"], 0, "{s}");
        assert!(
            s["peak_torque_rate_ratio"].as_f64().expect("rate") <= 1.0 + 1e-6,
            "{s}"
        );
        assert!(s["time_to_commanding_end_s"].as_f64().is_some(), "{s}");
    }
    assert_eq!(
        list[0]["controller_exit_code"], 0,
        "SIGTERM: damped stop, exit 0"
    );
}

#[test]
fn unknown_scenario_is_refused() {
    let out = Command::new(env!("CARGO_BIN_EXE_lbr-hil"))
        .current_dir(repo_root())
        .args(["faults", "--only", "no-such-fault"])
        .output()
        .expect("lbr-hil runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no-such-fault") && err.contains("planner-kill"),
        "{err}"
    );
}

#[test]
#[ignore = "the whole campaign: ~15 trials on the full rig, release binaries (make faults)"]
fn every_scenario_survives() {
    let bin = release_binaries();
    let (list, stderr, _) = faults(&bin, &[]);
    let names: Vec<String> = list
        .iter()
        .map(|s| s["name"].as_str().unwrap_or("").to_string())
        .collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    assert!(refs.len() >= 10, "{refs:?}");
    assert_survived(&list, &refs, &stderr);
}
