//! CI's short campaign: `lbr-hil campaign --first 3 --trials 3 --json` on the full
//! rig — mock robot, scene, gripper and vision stand-in in `lbr-hil`, the real `lbr-controller`
//! and `lbr-planner run` as child processes over real UDP and iceoryx2 — must grasp and place in
//! every trial, replan in every moving trial, with no safety stop and no FRI session loss (the
//! rig turns either into a trial failure with its reason, so `failure == null` covers both).
//!
//! The three trials are the campaign's trials 3–5: green block moved once mid-approach, plier
//! at rest, scissors on the linear conveyor. (Not trials 0–2, conveyor, turntable and hand: a
//! hand-held grasp takes 5–75 s and one in 30 has run out of time.)
//! The campaign runs in lockstep (simulated time conducted by the mock robot), twice: the two
//! JSON outputs must agree in everything but their wall-clock fields. Runtime ≈ 20 s after the
//! release build.
// A test here is one scenario that reads best top to bottom, step after step.
#![allow(clippy::too_many_lines)]

use lbrgrasp_tests::{release_binaries, run_hil_json, target_dir, SHORT_CAMPAIGN};

/// The JSON of a campaign without its wall-clock fields (`wall_s`, `host_steal_ms`): what
/// depends on the seed and the configuration alone.
fn without_wall_clock(mut json: serde_json::Value) -> serde_json::Value {
    if let Some(o) = json.as_object_mut() {
        o.remove("wall_s");
    }
    for t in json["trials"].as_array_mut().into_iter().flatten() {
        if let Some(o) = t.as_object_mut() {
            o.remove("wall_s");
            o.remove("host_steal_ms");
        }
    }
    json
}

#[test]
fn short_campaign_grasps_and_places_every_object() {
    let bin = release_binaries();
    let run = |n: usize| {
        let out_dir = target_dir()
            .join("hil-e2e")
            .join(format!("campaign-{}-{n}", std::process::id()));
        // Simulated time: no verdict here depends on how fast or how steadily the host runs.
        let args = [&SHORT_CAMPAIGN[..], &["--clock", "lockstep"]].concat();
        let (out, stderr, json) =
            run_hil_json(&bin.join("lbr-hil"), "campaign", &args, &bin, &out_dir);
        (out_dir, out, stderr, json)
    };
    let (out_dir, out, stderr, json) = run(1);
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
    // Lockstep: no answer was waited for past its bound, and a second run is the same.
    for t in trials {
        assert_eq!(t["clock"], "lockstep");
        assert_eq!(t["lockstep_stalls"], 0, "{t}");
    }
    let (_, out2, stderr2, json2) = run(2);
    assert!(out2.status.success(), "second campaign failed:\n{stderr2}");
    assert_eq!(
        without_wall_clock(json.clone()),
        without_wall_clock(json2),
        "two lockstep runs of the same seed differ"
    );
}
