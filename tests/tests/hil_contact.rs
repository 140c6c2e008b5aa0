//! The controller's contact check on the full rig: `lbr-hil faults --only contact` pushes the
//! flange upwards mid-approach (rising to 60 N in 0.3 s and back within 1 s: the arm coming
//! down on a hand). The controller must latch fault 108 before the push reaches 55 N, hold
//! without driving on into the push, and end the task with the fault; no safety stop, no
//! session loss. With the check off (limits of 1000 N·m) the arm drives 0.2 m on through the
//! push and completes the task, which this test also shows. Both run in lockstep (simulated
//! time: the verdict does not depend on the host). Runtime ≈ 10 s after the release build.

use std::path::Path;
use std::process::Command;

use lbrgrasp_shared::reason::Reason;
use lbrgrasp_tests::{config_copy, release_binaries, repo_root, target_dir};

fn contact(bin: &Path, config: &Path, out: &Path) -> (serde_json::Value, String) {
    let o = Command::new(bin.join("lbr-hil"))
        .current_dir(repo_root())
        .args([
            "faults", "--only", "contact", "--clock", "lockstep", "--json", "--out",
        ])
        .arg(out)
        .arg("--bin-dir")
        .arg(bin)
        .arg("--config-dir")
        .arg(config)
        .output()
        .expect("lbr-hil runs");
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    let json: serde_json::Value = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("faults JSON does not parse ({e}); stderr:\n{stderr}"));
    (json["scenarios"][0].clone(), stderr)
}

#[test]
fn a_push_on_the_flange_latches_the_contact_fault_and_the_arm_holds() {
    let bin = release_binaries();
    let dir = target_dir()
        .join("hil-e2e")
        .join(format!("contact-{}", std::process::id()));
    let (s, stderr) = contact(&bin, &repo_root().join("config"), &dir.join("on"));
    assert_eq!(s["survived"], true, "{s}\nstderr:\n{stderr}");
    assert_eq!(s["fault_code"], Reason::ExternalTorque.code(), "{s}");
    let f = s["force_at_fault_n"].as_f64().expect("force at the fault");
    assert!(f > 20.0 && f <= 55.0, "fault at {f} N: {s}");
    let on = s["travel_into_push_after_fault_m"]
        .as_f64()
        .expect("travel");
    assert!(on < 0.01, "the arm drove {on} m on into the push: {s}");
    assert_eq!(s["safety_stops"], 0);
    assert_eq!(s["session_losses"], 0);
    assert_eq!(s["grasped"], false, "the task ends with the fault");

    // The same push with the check off: nothing stops the arm.
    let config = config_copy(&dir.join("off-config"));
    let ctl = std::fs::read_to_string(config.join("controller.toml")).expect("controller.toml");
    let key = "external_torque_limit = [30.0, 30.0, 20.0, 20.0, 10.0, 10.0, 10.0]";
    assert!(ctl.contains(key), "controller.toml has no `{key}`");
    std::fs::write(
        config.join("controller.toml"),
        ctl.replace(
            key,
            "external_torque_limit = [1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0]",
        ),
    )
    .expect("write controller.toml");
    let (s, stderr) = contact(&bin, &config, &dir.join("off"));
    assert_eq!(s["survived"], false, "{s}\nstderr:\n{stderr}");
    assert!(s["fault_code"].is_null(), "no fault without the check: {s}");
    let before = s["travel_into_push_before_fault_m"]
        .as_f64()
        .expect("travel");
    assert!(
        before > 0.1,
        "the arm drove on {before} m through the push: {s}"
    );
}
