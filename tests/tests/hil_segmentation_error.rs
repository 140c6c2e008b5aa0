//! The vision stand-in's seeded segmentation error on the full rig (closed-loop replanning in
//! every moving trial, each failure with its reason): with
//! `vision.detection_failure_probability = 1` every pose of the trial is the blue block's moved
//! by 3–8 cm and turned by up to 0.6 rad (twice the shipped `segmentation_yaw_rad`, see below).
//! The planner must still follow the moving object and replan, every grasp closes next to the
//! block or turned against it (beyond the 0.2 rad yaw tolerance), and the trial ends in a named
//! failure: no safety stop, no session loss, the seeded failure in the reason. In lockstep
//! (simulated time). Runtime ≈ 10 s after the release build.
// A test here is one scenario that reads best top to bottom, step after step.
#![allow(clippy::too_many_lines)]

use std::process::Command;

use lbrgrasp_tests::{config_copy, release_binaries, repo_root, target_dir};

#[test]
fn a_segmentation_error_is_replanned_towards_and_named_in_the_failure() {
    let bin = release_binaries();
    let dir = target_dir()
        .join("hil-e2e")
        .join(format!("segmentation-{}", std::process::id()));
    let config = config_copy(&dir);
    let scene = std::fs::read_to_string(config.join("scene.toml")).expect("scene.toml");
    let from = "detection_failure_probability = 0.02";
    assert!(scene.contains(from), "scene.toml has no `{from}`");
    // Twice the shipped yaw offset (±0.6 rad; seed 1 draws about −0.48): the position offset
    // of seed 1 (33 mm) alone can lie along the jaws and within the block's tolerances (seen
    // once: the fourth close grasped at 29 mm), but no close is within the 0.2 rad yaw
    // tolerance of a pose 0.48 rad off. (A larger position offset instead moved the pre-grasp
    // out of reach: "unreachable", not the misses this test is about.)
    let yaw = "segmentation_yaw_rad = 0.3";
    assert!(scene.contains(yaw), "scene.toml has no `{yaw}`");
    std::fs::write(
        config.join("scene.toml"),
        scene
            .replace(from, "detection_failure_probability = 1.0")
            .replace(yaw, "segmentation_yaw_rad = 0.6"),
    )
    .expect("write scene.toml");

    let run = || {
        Command::new(bin.join("lbr-hil"))
            .current_dir(repo_root())
            .args([
                "run",
                "--object",
                "blue block",
                "--motion",
                "linear",
                "--seed",
                "1",
                "--timeout-s",
                "40",
                "--clock",
                "lockstep",
            ])
            .arg("--out")
            .arg(dir.join("run"))
            .arg("--bin-dir")
            .arg(&bin)
            .arg("--config-dir")
            .arg(&config)
            .output()
            .expect("lbr-hil runs")
    };
    let result_line = |stdout: &str| {
        stdout
            .lines()
            .find(|l| l.starts_with("RESULT "))
            .map(str::to_owned)
    };
    let out = run();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let all = format!("stdout:\n{stdout}\nstderr:\n{stderr}");
    assert_eq!(out.status.code(), Some(1), "exit code; {all}");
    let result = result_line(&stdout).unwrap_or_else(|| panic!("no RESULT line; {all}"));
    let field = |key: &str| {
        result
            .split_whitespace()
            .find_map(|w| w.strip_prefix(key))
            .unwrap_or_else(|| panic!("no {key} in {result}"))
    };
    assert_eq!(field("grasped="), "no", "{result}");
    assert_eq!(field("safety_stops="), "0", "{result}");
    assert_eq!(field("session_losses="), "0", "{result}");
    let replans: u64 = field("replans=")
        .parse()
        .unwrap_or_else(|e| panic!("replans: {e}; {result}"));
    assert!(
        replans > 5,
        "the planner must follow the moving (wrong) pose: {replans} replans; {all}"
    );
    // The planner gave up after its grasp attempts, and the rig names the seeded cause.
    assert!(
        result.contains("grasp failed") && result.contains("segmentation error"),
        "failure reason: {result}"
    );
    assert!(
        stdout.contains("seeded detection failure this trial: segmentation error"),
        "the rig logs the seeded failure; {all}"
    );
    assert!(
        stdout.matches("grasp missed").count() >= 2,
        "every close misses the block; {all}"
    );
    assert!(dir.join("run").join("report.md").is_file());
}
