//! TLS with mutual authentication and access control on loopback, with certificates the test
//! makes itself with `openssl` (skipped, with the reason printed, where it is not installed).
//!
//! A peer without a certificate, or with one from another CA, gets nothing in and nothing out;
//! an authenticated peer reads telemetry; only the operator's certificate may send commands
//! and only the vision host's may publish detections; a plain TCP peer on loopback reads
//! telemetry but may not command (`local_may_command = false`). Negative checks are made over the window
//! in which the positive controls succeed (a wait for events, never a fixed time).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use common::{prefix, wait_for, Running};
use lbrgrasp_bridge::config::BridgeConfig;
use lbrgrasp_bridge::ros2::msg::encode;
use lbrgrasp_bridge::ros2::msg::std_msgs::StringMsg;
use lbrgrasp_shared::ipc::{node, open_service};
use lbrgrasp_shared::msg::{
    ControllerState, ObjectPose, PlannerCommand, VisionQuery, SERVICE_CONTROLLER_STATE,
    SERVICE_OBJECT_POSE, SERVICE_PLANNER_COMMAND, SERVICE_VISION_QUERY,
};
use lbrgrasp_shared::time::MonoNs;
use zenoh::Wait;

const JOINT_STATES: &str = "0/lbr/joint_states/**";
const COMMAND: &str = "0/lbr/command/std_msgs::msg::dds_::String_/\
    RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
const DETECTIONS: &str = "0/lbr/detections/vision_msgs::msg::dds_::Detection3DArray_/\
    RIHS01_793f5eab9595ac1c0da07873cc859db42eae51f0ee76056db8562515d830e018";

/// `deploy/make-certificates.sh` with `args`, the script the deployment uses (valid 2 days).
fn make_certificates(args: &[&str]) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/make-certificates.sh");
    let out = Command::new("bash")
        .arg(&script)
        .args(args)
        .env("DAYS", "2")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "make-certificates.sh {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A CA `name` (`name.pem`, `name.key`) in `dir`.
fn make_ca(dir: &Path, name: &str) {
    make_certificates(&["ca", &dir.to_string_lossy(), name]);
}

/// A host certificate with common name `cn` signed by CA `ca`: `file.pem`, `file.key`.
fn make_cert(dir: &Path, ca: &str, cn: &str, file: &str) {
    let dir = dir.to_string_lossy();
    make_certificates(&["host", &dir, ca, file, cn, "DNS:localhost,IP:127.0.0.1"]);
}

fn certificates() -> Option<PathBuf> {
    if Command::new("openssl").arg("version").output().is_err() {
        eprintln!("skipped: openssl is not installed, so no test certificates can be made");
        return None;
    }
    let dir = std::env::temp_dir().join(format!("lbr-bridge-tls-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    make_ca(&dir, "ca");
    make_ca(&dir, "other-ca");
    make_cert(&dir, "ca", "lbr-bridge", "bridge");
    make_cert(&dir, "ca", "lbr-operator", "operator");
    make_cert(&dir, "ca", "lbr-vision", "vision");
    make_cert(&dir, "other-ca", "lbr-operator", "stranger");
    Some(dir)
}

/// A peer connecting to the bridge over TLS with CA `ca` and, if given, certificate `cert`.
fn peer(dir: &Path, port: u16, cert: Option<&str>) -> zenoh::Session {
    let p = |f: &str| format!("\"{}\"", dir.join(f).to_string_lossy());
    let mut c = zenoh::Config::default();
    let tls = "transport/link/tls";
    for (k, v) in [
        ("mode", "\"peer\"".to_owned()),
        ("listen/endpoints", "[]".to_owned()),
        ("connect/endpoints", format!("[\"tls/127.0.0.1:{port}\"]")),
        ("scouting/multicast/enabled", "false".to_owned()),
        (&format!("{tls}/root_ca_certificate"), p("ca.pem")),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    if let Some(cert) = cert {
        c.insert_json5(
            &format!("{tls}/connect_certificate"),
            &p(&format!("{cert}.pem")),
        )
        .unwrap();
        c.insert_json5(
            &format!("{tls}/connect_private_key"),
            &p(&format!("{cert}.key")),
        )
        .unwrap();
        c.insert_json5(&format!("{tls}/enable_mtls"), "true")
            .unwrap();
    }
    zenoh::open(c).wait().unwrap()
}

fn bridge_config(dir: &Path, port: u16, local_port: u16) -> BridgeConfig {
    let p = |f: &str| dir.join(f).to_string_lossy().into_owned();
    BridgeConfig::from_toml(&format!(
        "prefix = \"{}\"\n[zenoh]\n\
         listen = [\"tls/127.0.0.1:{port}\", \"tcp/127.0.0.1:{local_port}\"]\n\
         [tls]\nroot_ca_certificate = \"{}\"\ncertificate = \"{}\"\nprivate_key = \"{}\"\n\
         mutual = true\n[access]\nenabled = true\nlocal_may_command = false\n\
         [limits]\nstatus_line_period_s = 0.0\n",
        prefix("tls"),
        p("ca.pem"),
        p("bridge.pem"),
        p("bridge.key"),
    ))
    .unwrap()
}

/// A detection of the orange drill at `x` m (who sent it shows in `x`).
fn detection(x: f64) -> Vec<u8> {
    encode(&common::detections(x, common::utc_now()))
}

fn command(text: &str) -> Vec<u8> {
    encode(&StringMsg { data: text.into() })
}

#[test]
fn only_the_right_certificates_get_in_and_strangers_get_nothing() {
    let Some(dir) = certificates() else { return };
    let (port, local_port) = (common::free_port(), common::free_port());
    let _bridge = Running::start(bridge_config(&dir, port, local_port));
    let ipc = node(None).unwrap();
    let pre = prefix("tls");
    let state_svc = open_service::<ControllerState>(&ipc, &pre, &SERVICE_CONTROLLER_STATE).unwrap();
    let state_pub = state_svc.publisher().unwrap();
    let cmd_svc = open_service::<PlannerCommand>(&ipc, &pre, &SERVICE_PLANNER_COMMAND).unwrap();
    let commands = cmd_svc.subscriber().unwrap();
    let pose_svc = open_service::<ObjectPose>(&ipc, &pre, &SERVICE_OBJECT_POSE).unwrap();
    let poses = pose_svc.subscriber().unwrap();
    let query_svc = open_service::<VisionQuery>(&ipc, &pre, &SERVICE_VISION_QUERY).unwrap();
    let query_pub = query_svc.publisher().unwrap();
    query_pub
        .send_copy(VisionQuery::track(1, "orange drill").unwrap())
        .unwrap();

    let strangers = [peer(&dir, port, None), peer(&dir, port, Some("stranger"))];
    let stranger_subs: Vec<_> = strangers
        .iter()
        .map(|s| s.declare_subscriber(JOINT_STATES).wait().unwrap())
        .collect();
    let operator = peer(&dir, port, Some("operator"));
    let vision = peer(&dir, port, Some("vision"));
    let operator_states = operator.declare_subscriber(JOINT_STATES).wait().unwrap();
    // A plain TCP peer on loopback: reads telemetry, may not command (local_may_command off).
    let local = common::session(local_port);
    let local_states = local.declare_subscriber(JOINT_STATES).wait().unwrap();

    // Positive controls: the operator reads joint states and its command arrives; the vision
    // host's detection arrives. Meanwhile everybody else tries too.
    let (mut got_state, mut got_command, mut got_pose) = (false, false, false);
    let mut got_local_state = false;
    let mut texts = Vec::new();
    let mut pose_x = Vec::new();
    wait_for(
        "operator telemetry, operator command and vision detection",
        || {
            state_pub
                .send_copy(ControllerState {
                    monotonic_ns: MonoNs::now().as_nanos(),
                    ..ControllerState::default()
                })
                .unwrap();
            for s in &strangers {
                s.put(COMMAND, command("stranger command")).wait().unwrap();
                s.put(DETECTIONS, detection(0.3)).wait().unwrap();
            }
            vision
                .put(COMMAND, command("vision command"))
                .wait()
                .unwrap();
            operator.put(DETECTIONS, detection(0.4)).wait().unwrap();
            if !got_command {
                operator
                    .put(COMMAND, command("operator command"))
                    .wait()
                    .unwrap();
            }
            if !got_pose {
                vision.put(DETECTIONS, detection(0.5)).wait().unwrap();
            }
            std::thread::sleep(Duration::from_millis(20));
            got_state |= operator_states.try_recv().ok().flatten().is_some();
            got_local_state |= local_states.try_recv().ok().flatten().is_some();
            while let Some(c) = commands.receive().unwrap() {
                texts.push(c.payload().validate().unwrap().to_owned());
                got_command = true;
            }
            while let Some(p) = poses.receive().unwrap() {
                pose_x.push(p.payload().position[0]);
                got_pose = true;
            }
            (got_state && got_local_state && got_command && got_pose).then_some(())
        },
    );
    assert!(texts.iter().all(|t| t == "operator command"), "{texts:?}");
    // Only the vision peer's detections (x = 0.5) pass, the operator's and strangers' do not.
    assert!(pose_x.iter().all(|x| *x == 0.5), "{pose_x:?}");
    for sub in &stranger_subs {
        assert!(
            sub.try_recv().ok().flatten().is_none(),
            "a stranger got telemetry"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
