//! `lbr-hil soak` end to end: the real `lbr-hil`, `lbr-controller` and
//! `lbr-planner run` over real UDP and iceoryx2, faults drawn per trial.
//!
//! The one-trial test runs one static trial (budget 0.01 min, `--max-trials 1`, ~17 s in debug)
//! with the binaries of this test's own profile (built here only if missing, e.g. under
//! `cargo test -p lbrgrasp-hil`), a 500 ms quality window as the soak uses, and checks the counts
//! and the exit code. The multi-minute soak over all
//! motions is `#[ignore]` (run it with `make soak` or `--include-ignored` in release).
// A test here is one scenario that reads best top to bottom, step after step.
#![allow(clippy::too_many_lines)]

use lbrgrasp_tests::run_hil_json;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .expect("hil/ sits in the workspace root")
}

/// `<target>/<profile>/` of this test run, with `lbr-controller` and `lbr-planner` there (same
/// profile as this test). `cargo test --workspace` (`make test`) has built them before any test
/// runs, and they are used as they are: a `cargo build -p …` of a subset of the workspace may
/// unify features differently and rebuild dependencies inside the test. Only when they are
/// missing (`cargo test -p lbrgrasp-hil` alone) are they built here.
fn rig_binaries() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let profile_dir = exe
        .ancestors()
        .nth(2)
        .map(Path::to_path_buf)
        .expect("test executable is inside <target>/<profile>/deps/");
    if ["lbr-controller", "lbr-planner"]
        .iter()
        .all(|b| profile_dir.join(b).is_file())
    {
        return profile_dir;
    }
    let target = profile_dir.parent().expect("target folder").to_path_buf();
    let release = profile_dir.file_name().is_some_and(|n| n == "release");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(repo_root()).args([
        "build",
        "-p",
        "lbrgrasp-controller",
        "-p",
        "lbrgrasp-planner",
        "--target-dir",
    ]);
    cmd.arg(&target);
    if release {
        cmd.arg("--release");
    }
    let out = cmd.output().expect("cargo runs");
    assert!(
        out.status.success(),
        "building the rig binaries failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for b in ["lbr-controller", "lbr-planner"] {
        assert!(profile_dir.join(b).is_file(), "{b} missing after the build");
    }
    profile_dir
}

fn soak(args: &[&str], out_dir: Option<&Path>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_lbr-hil"));
    cmd.current_dir(repo_root()).arg("soak").args(args);
    if let Some(d) = out_dir {
        cmd.arg("--out").arg(d);
    }
    cmd.output().expect("lbr-hil runs")
}

/// A soak on the rig binaries in `bin` with the shipped configuration and a 500 ms quality
/// window: its output, stderr and JSON counts.
fn rig_soak(bin: &Path, args: &[&str], out_dir: &Path) -> (Output, String, serde_json::Value) {
    let args = [args, &["--quality-window-ms", "500"]].concat();
    let exe = Path::new(env!("CARGO_BIN_EXE_lbr-hil"));
    run_hil_json(exe, "soak", &args, bin, out_dir)
}

#[test]
fn soak_refuses_bad_arguments_with_a_message() {
    let out = soak(&["--minutes", "0"], None);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--minutes"));
    let out = soak(&["--minutes", "1", "--motions", "static,teleport"], None);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("teleport") && err.contains("random_walk"),
        "{err}"
    );
    let out = soak(&["--minutes", "1", "--max-loss-pct", "150"], None);
    assert_eq!(out.status.code(), Some(2));
}

// Runs in every profile: the debug lbr-controller has had an 8 MiB RT stack since 393688b, and
// the mock robot judges replies at the wire, so a debug rig on a loaded host stays commanding
// (17–19 s per run in debug, once the binaries are built).
#[test]
fn one_static_trial_soak_is_healthy_and_counted() {
    let bin = rig_binaries();
    let out_dir = std::env::temp_dir().join(format!("lbrhil-soak-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out_dir);
    let run = || {
        let _ = std::fs::remove_dir_all(&out_dir);
        let args = [
            "--minutes",
            "0.01",
            "--max-trials",
            "1",
            "--motions",
            "static",
            "--seed",
            "3",
            "--timeout-s",
            "90",
            "--clock",
            "lockstep",
        ];
        rig_soak(&bin, &args, &out_dir)
    };
    // Lockstep: the verdict does not depend on how the host runs.
    let (out, stderr, json) = run();
    assert_eq!(json["trials"], 1, "one trial; stderr:\n{stderr}");
    assert_eq!(json["safety_stops"], 0, "stderr:\n{stderr}");
    assert_eq!(json["session_losses"], 0, "stderr:\n{stderr}");
    assert_eq!(json["process_crashes"], 0, "stderr:\n{stderr}");
    assert!(out.status.success(), "healthy soak must exit 0:\n{stderr}");
    let t = &json["per_trial"][0];
    assert_eq!(t["motion"], "static");
    assert_eq!(t["object"], "orange drill");
    // The controller ended with its exit summary, and the counts come from it.
    assert!(t["controller"].is_object(), "no controller summary: {t}");
    let dropped: u64 = [
        "decode_errors",
        "foreign_dropped",
        "non_finite_dropped",
        "out_of_order_dropped",
    ]
    .iter()
    .map(|k| t["controller"][*k].as_u64().expect("count"))
    .sum();
    assert_eq!(json["controller_rejected_datagrams"], dropped);
    let err = json["max_tracking_error_rad"].as_f64().expect("tracking");
    assert!(
        err.is_finite() && err > 0.0 && err < 0.1,
        "tracking error {err} rad"
    );
    // The faults of the trial reached the rig through its config folder.
    let loss = t["faults"]["loss_pct"].as_f64().expect("loss");
    assert!((0.0..=2.0).contains(&loss));
    let hil = std::fs::read_to_string(
        out_dir
            .join(t["name"].as_str().expect("name"))
            .join("config/hil.toml"),
    )
    .expect("trial hil.toml");
    let table: toml::Table = hil.parse().expect("toml");
    assert_eq!(
        table["mock_fri"]["faults"]["loss_pct"].as_float(),
        Some(loss)
    );
    // The files the soak promises.
    assert!(out_dir.join("soak.json").is_file() && out_dir.join("soak.txt").is_file());
    let _ = std::fs::remove_dir_all(&out_dir);
}

// Minutes of rig time; run in release (`make soak SOAK_MINUTES=5` is the same with progress).
#[test]
#[ignore = "a 5-minute soak on the full rig; run in release with --include-ignored"]
fn five_minute_soak_over_all_motions_is_healthy() {
    let bin = rig_binaries();
    let out_dir = std::env::temp_dir().join(format!("lbrhil-soak5-{}", std::process::id()));
    let (out, _, json) = rig_soak(&bin, &["--minutes", "5"], &out_dir);
    assert!(json["trials"].as_u64().is_some_and(|n| n >= 3), "{json}");
    assert!(
        out.status.success(),
        "unhealthy soak:\n{}",
        json["failures_by_reason"]
    );
}
