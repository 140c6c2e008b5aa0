//! CI's short campaign: `lbr-hil campaign --first 3 --trials 3 --json` on the full
//! rig — mock robot, scene, gripper and vision stand-in in `lbr-hil`, the real `lbr-controller`
//! and `lbr-planner run` as child processes over real UDP and iceoryx2 — must grasp and place in
//! every trial, replan in every moving trial, with no safety stop and no FRI session loss (the
//! rig turns either into a trial failure with its reason, so `failure == null` covers both).
//!
//! The three trials are the campaign's trials 3–5: green block moved once mid-approach, plier
//! at rest, scissors on the linear conveyor. (Not trials 0–2, conveyor, turntable and hand: a
//! hand-held grasp takes 5–75 s and one in 30 has run out of time.)
//! Runtime ≈ 1 min after the release build.
// A test here is one scenario that reads best top to bottom, step after step.
#![allow(clippy::too_many_lines)]

use lbrgrasp_tests::{
    lost_to_host_stall, release_binaries, run_hil_json, target_dir, HOST_STALL_ATTEMPTS,
};

#[test]
fn short_campaign_grasps_and_places_every_object() {
    let bin = release_binaries();
    let run = |attempt: usize| {
        let out_dir = target_dir()
            .join("hil-e2e")
            .join(format!("campaign-{}-{attempt}", std::process::id()));
        let args = [
            "--first",
            "3",
            "--trials",
            "3",
            "--seed",
            "1",
            "--timeout-s",
            "60",
            // A 500 ms quality window: a shared CI host stalls for tens of ms now and then,
            // which would end commanding with the 100 ms default and test the host, not the
            // software.
            "--quality-window-ms",
            "500",
        ];
        let (out, stderr, json) =
            run_hil_json(&bin.join("lbr-hil"), "campaign", &args, &bin, &out_dir);
        (out_dir, out, stderr, json)
    };
    // Failed trials that a starved VM explains (session loss, start-up timeout, stale-input
    // fault, each with measured hypervisor steal): the campaign runs again, at most
    // HOST_STALL_ATTEMPTS times; any other failure fails at once.
    let stalled = |json: &serde_json::Value| {
        let failed: Vec<_> = json["trials"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|t| !t["failure"].is_null())
            .collect();
        !failed.is_empty()
            && failed.iter().all(|t| {
                lost_to_host_stall(
                    t["failure"].as_str().unwrap_or_default(),
                    t["host_steal_ms"].as_u64(),
                )
            })
    };
    let (mut out_dir, mut out, mut stderr, mut json) = run(1);
    for attempt in 2..=HOST_STALL_ATTEMPTS {
        if !stalled(&json) {
            break;
        }
        eprintln!(
            "trials lost to host stalls (attempt {}); running the campaign again:\n{stderr}",
            attempt - 1
        );
        (out_dir, out, stderr, json) = run(attempt);
    }
    assert!(out.status.success(), "lbr-hil campaign failed:\n{stderr}");
    let trials = json["trials"].as_array().expect("trials array");
    assert_eq!(trials.len(), 3, "three trials; stderr:\n{stderr}");
    for t in trials {
        let name = format!("{} / {}", t["object"], t["motion"]);
        assert_eq!(
            t["failure"],
            serde_json::Value::Null,
            "{name} failed; stderr:\n{stderr}"
        );
        assert_eq!(t["grasped"], true, "{name} not grasped");
        assert_eq!(t["placed"], true, "{name} not placed");
        assert!(
            t["time_to_grasp_s"].as_f64().is_some_and(|v| v > 0.0),
            "{name}: time to grasp"
        );
        if t["motion"] != "static" {
            assert!(
                t["replans"].as_u64().is_some_and(|r| r > 0),
                "{name}: no replanning"
            );
        }
        let err = t["max_tracking_error_rad"]
            .as_f64()
            .expect("tracking error");
        assert!(
            err.is_finite() && err < 0.1,
            "{name}: tracking error {err} rad"
        );
    }
    assert_eq!(json["success_rate"].as_f64(), Some(1.0));
    // Every trial left a complete report folder (report.md is written last).
    let reports = std::fs::read_dir(&out_dir)
        .expect("campaign folder")
        .filter_map(Result::ok)
        .filter(|e| e.path().join("report.md").is_file())
        .count();
    assert_eq!(
        reports,
        3,
        "per-trial report folders in {}",
        out_dir.display()
    );
    assert!(out_dir.join("campaign.json").is_file());
}
