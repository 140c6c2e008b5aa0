//! The rig on the wall clock (`make e2e-realtime`, not `make test`): the same short campaign as
//! `hil_campaign.rs` with every process keeping its own time, as on the cell. Its verdict
//! depends on the host: a VM that stalls for longer than the quality window loses the FRI
//! session, as a real robot would. The 500 ms window tolerates the tens-of-ms stalls of a
//! shared 2-core VM.

use lbrgrasp_tests::{release_binaries, run_hil_json, target_dir, SHORT_CAMPAIGN};

#[test]
#[ignore = "real time: judged by the host's timing (make e2e-realtime)"]
fn realtime_short_campaign_grasps_and_places_every_object() {
    let bin = release_binaries();
    let out_dir = target_dir()
        .join("hil-e2e")
        .join(format!("campaign-realtime-{}", std::process::id()));
    let args = [&SHORT_CAMPAIGN[..], &["--quality-window-ms", "500"]].concat();
    let (out, stderr, json) = run_hil_json(&bin.join("lbr-hil"), "campaign", &args, &bin, &out_dir);
    assert!(out.status.success(), "lbr-hil campaign failed:\n{stderr}");
    for t in json["trials"].as_array().expect("trials") {
        assert_eq!(t["clock"], "realtime");
        assert_eq!(
            t["failure"],
            serde_json::Value::Null,
            "{t}\nstderr:\n{stderr}"
        );
    }
    assert_eq!(json["success_rate"].as_f64(), Some(1.0));
}
