//! The vision stand-in over zenoh on the full rig (`lbr-hil run --vision-transport zenoh`):
//! the stand-in as its own process, `lbr-bridge` beside the controller and planner.
//!
//! - over loopback: a grasp with the Rust stand-in, a grasp driven by detections the Python
//!   example (`examples/vision_node_zenoh.py`, eclipse-zenoh + rosbags) publishes, and a flood
//!   of unasked-for detections that does not starve the planner, and an independent decoder
//!   (`tests/python/telemetry_listener.py`: rosbags' type hashes and CDR, eclipse-zenoh as a
//!   client) that reads the arm's state off `/lbr/joint_states` and `/lbr/tcp_pose`;
//! - across a network namespace (root and `ip` needed, skipped with the reason otherwise): the
//!   stand-in inside a namespace of its own joined by a veth pair, the bridge listening on the
//!   veth address with mutual TLS and access control (certificates made here with `openssl`),
//!   a grasp; then a partition (veth down mid-approach): the planner hovers on stale poses and
//!   grasps once the link is back.
//!
//! Verdicts come from the rig's own reports (its progress events, the `RESULT` line, the
//! bridge's and the stand-in's exit counters), never from host timing. The namespace, the veth
//! pair and the processes are removed by Drop guards, also when a test fails.
//!
//! These tests build zenoh (the rig binaries with `--features zenoh`) and are run by
//! `make test-zenoh` (`cargo test --release -p lbrgrasp-tests --test zenoh_rig -- --ignored
//! --test-threads 1`), not by `make test`.
// A test here is one scenario that reads best top to bottom.
#![allow(clippy::too_many_lines)]

use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use lbrgrasp_tests::{build_release, repo_root, target_dir};

/// The rig binaries with the zenoh stand-in and `lbr-bridge`, release, in this test's target
/// folder; returns `<target>/release`. `LBR_ZENOH_BIN_DIR` names a folder of binaries built
/// that way instead (no build).
fn zenoh_binaries() -> PathBuf {
    if let Some(dir) = std::env::var_os("LBR_ZENOH_BIN_DIR") {
        return PathBuf::from(dir);
    }
    build_release(
        &[
            "-p",
            "lbrgrasp-bridge",
            "--features",
            "lbrgrasp-hil/zenoh,lbrgrasp-bridge/zenoh",
        ],
        &["lbr-hil", "lbr-controller", "lbr-planner", "lbr-bridge"],
    )
}

fn free_port() -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind");
    l.local_addr().expect("addr").port()
}

fn out_dir(tag: &str) -> PathBuf {
    let d = target_dir()
        .join("hil-e2e")
        .join(format!("zenoh-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("out dir");
    d
}

/// A running `lbr-hil run`, its progress lines on a channel; killed on drop.
struct Rig {
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Rig {
    fn start(bin: &Path, out: &Path, args: &[String]) -> Self {
        let mut child = Command::new(bin.join("lbr-hil"))
            .current_dir(repo_root())
            .arg("run")
            .args(args)
            .arg("--out")
            .arg(out)
            .arg("--bin-dir")
            .arg(bin)
            .arg("--config-dir")
            .arg(repo_root().join("config"))
            .args(["--quality-window-ms", "500", "--timeout-s", "90"])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("lbr-hil starts");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                println!("{line}");
                if tx.send(line).is_err() {
                    return;
                }
            }
        });
        Self {
            child,
            lines,
            seen: Vec::new(),
        }
    }

    /// Reads progress until a line contains `what` (`None` when the run ended first).
    fn wait_for(&mut self, what: &str) -> Option<String> {
        while let Ok(line) = self.lines.recv() {
            self.seen.push(line.clone());
            if line.contains(what) {
                return Some(line);
            }
        }
        None
    }

    /// Reads to the end; every line and the `RESULT` line.
    fn finish(mut self) -> (Vec<String>, String) {
        while let Ok(line) = self.lines.recv() {
            self.seen.push(line);
        }
        let _ = self.child.wait();
        let result = self
            .seen
            .iter()
            .find(|l| l.starts_with("RESULT"))
            .cloned()
            .unwrap_or_default();
        (std::mem::take(&mut self.seen), result)
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The scene time in s of a progress line `[   12.34 s] …`.
fn scene_time(line: &str) -> Option<f64> {
    line.strip_prefix('[')?
        .split_once(" s]")?
        .0
        .trim()
        .parse()
        .ok()
}

fn zenoh_args(endpoint: &str) -> Vec<String> {
    ["--vision-transport", "zenoh", "--zenoh-endpoint", endpoint]
        .iter()
        .map(|s| (*s).to_string())
        .collect()
}

fn trial(object: &str, motion: &str, seed: u64) -> Vec<String> {
    vec![
        "--object".into(),
        object.into(),
        "--motion".into(),
        motion.into(),
        "--seed".into(),
        seed.to_string(),
    ]
}

/// A trial over zenoh on loopback: the binaries, its report folder, a free endpoint and the
/// rig's arguments for `object` in `motion` with `seed`.
struct Loopback {
    bin: PathBuf,
    out: PathBuf,
    endpoint: String,
    args: Vec<String>,
}

fn loopback_trial(tag: &str, object: &str, motion: &str, seed: u64) -> Loopback {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut args = trial(object, motion, seed);
    args.extend(zenoh_args(&endpoint));
    Loopback {
        bin: zenoh_binaries(),
        out: out_dir(tag),
        endpoint,
        args,
    }
}

/// `name=N` out of a counters line (0 when absent).
fn counter(text: &str, name: &str) -> u64 {
    text.split([' ', ',', ';', '(', ')'])
        .find_map(|w| w.strip_prefix(&format!("{name}=")))
        .and_then(|v| v.trim_matches(|c: char| !c.is_ascii_digit()).parse().ok())
        .unwrap_or(0)
}

/// The bridge's exit counters line from the run's report folder.
fn bridge_counters(out: &Path) -> String {
    let log = std::fs::read_to_string(out.join("bridge.stderr.log")).unwrap_or_default();
    log.lines()
        .rev()
        .find(|l| l.contains("exit counters"))
        .unwrap_or("")
        .to_string()
}

fn assert_grasped(result: &str, lines: &[String]) {
    assert!(
        result.contains("grasped=yes") && result.contains("placed=yes"),
        "{result}\n{}",
        lines.join("\n")
    );
}

#[test]
#[ignore = "builds zenoh: make test-zenoh"]
fn the_zenoh_stand_in_drives_a_grasp_over_loopback() {
    let Loopback { bin, out, args, .. } = loopback_trial("loopback", "orange drill", "linear", 1);
    let (lines, result) = Rig::start(&bin, &out, &args).finish();
    assert_grasped(&result, &lines);
    let bridge = bridge_counters(&out);
    assert!(counter(&bridge, "detections") > 10, "{bridge}");
    let stats: Vec<&String> = lines
        .iter()
        .filter(|l| l.contains("stand-in on zenoh"))
        .collect();
    assert!(!stats.is_empty(), "the run says which transport it used");
}

fn python_ready() -> Result<(), String> {
    let ok = Command::new("python3")
        .args(["-c", "import zenoh, rosbags"])
        .output()
        .map_err(|e| format!("python3 does not run: {e}"))?;
    if ok.status.success() {
        Ok(())
    } else {
        Err("python3 lacks eclipse-zenoh or rosbags (make python-setup)".into())
    }
}

#[test]
#[ignore = "builds zenoh: make test-zenoh"]
fn a_detection_published_from_python_drives_a_grasp() {
    if let Err(why) = python_ready() {
        eprintln!("skipped: {why}");
        return;
    }
    let Loopback {
        bin, out, mut args, ..
    } = loopback_trial("python", "orange drill", "static", 2);
    let script = repo_root().join("examples").join("vision_node_zenoh.py");
    args.extend([
        "--vision-program".into(),
        format!("python3 {}", script.display()),
    ]);
    let (lines, result) = Rig::start(&bin, &out, &args).finish();
    assert_grasped(&result, &lines);
    let py = std::fs::read_to_string(out.join("vision.stderr.log")).unwrap_or_default();
    assert!(counter(&py, "published") > 10, "{py}");
    let bridge = bridge_counters(&out);
    assert!(counter(&bridge, "detections") > 10, "{bridge}");
}

#[test]
#[ignore = "builds zenoh: make test-zenoh"]
fn a_flood_of_detections_does_not_starve_the_planner() {
    let Loopback {
        bin, out, mut args, ..
    } = loopback_trial("flood", "orange drill", "linear", 1);
    // 500 arrays of 32 detections per second (16 000 detections/s) of a label nobody asked for.
    args.extend(["--vision-flood-hz".into(), "500".into()]);
    let (lines, result) = Rig::start(&bin, &out, &args).finish();
    assert_grasped(&result, &lines);
    let bridge = bridge_counters(&out);
    let flood = counter(&bridge, "unknown_label") + counter(&bridge, "queue_full");
    assert!(
        flood > 10_000,
        "the flood reached the bridge and was dropped: {bridge}"
    );
    // Segments kept coming: the planner planned to fresh poses throughout.
    let lat: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("pose_to_segment.json")).expect("latencies"),
    )
    .expect("json");
    let n = lat["pose_to_segment_ms"].as_array().map_or(0, Vec::len);
    assert!(n > 20, "{n} segments planned to fresh poses");
}

/// The last row of the rig's `trace.csv` as column name → value.
fn last_trace_row(out: &Path) -> std::collections::HashMap<String, f64> {
    let text = std::fs::read_to_string(out.join("trace.csv")).expect("trace.csv");
    let mut rows = text.lines();
    let header: Vec<&str> = rows.next().expect("trace header").split(',').collect();
    let last = rows.last().expect("trace rows");
    header
        .iter()
        .zip(last.split(','))
        .filter_map(|(k, v)| Some(((*k).to_string(), v.parse().ok()?)))
        .collect()
}

/// A JSON array of numbers as a vector (empty when absent).
fn numbers(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .into_iter()
        .flatten()
        .filter_map(serde_json::Value::as_f64)
        .collect()
}

#[test]
#[ignore = "builds zenoh: make test-zenoh"]
fn an_independent_decoder_reads_the_arms_state_from_the_key_expressions() {
    if let Err(why) = python_ready() {
        eprintln!("skipped: {why}");
        return;
    }
    let Loopback {
        bin,
        out,
        endpoint,
        args,
    } = loopback_trial("telemetry", "orange drill", "linear", 1);
    let rig = Rig::start(&bin, &out, &args);
    // rosbags' key expressions and CDR, no code of ours; it retries until the bridge listens
    // and stops when its stdin closes.
    let script = repo_root()
        .join("tests")
        .join("python")
        .join("telemetry_listener.py");
    let mut listener = Command::new("python3")
        .arg(&script)
        .args(["--connect", &endpoint, "--duration-s", "300"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("the listener starts");
    let (lines, result) = rig.finish();
    drop(listener.stdin.take());
    let heard = listener.wait_with_output().expect("the listener ends");
    assert_grasped(&result, &lines);
    let stdout = String::from_utf8_lossy(&heard.stdout);
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("listener summary ({e}): {stdout}"));
    println!("listener: {summary}");
    let bridge = bridge_counters(&out);

    // Joint states at the documented rate (100 Hz): many, never more than the bridge sent.
    let n = summary["joint_states"].as_u64().unwrap_or(0);
    let poses = summary["tcp_poses"].as_u64().unwrap_or(0);
    assert!(n > 20 && poses > 20, "{n} joint states, {poses} TCP poses");
    assert!(n <= counter(&bridge, "joint_states"), "{n} heard; {bridge}");
    assert_eq!(summary["undecodable"]["joint_states"], 0, "{summary}");
    assert_eq!(summary["undecodable"]["tcp_pose"], 0, "{summary}");
    assert_eq!(summary["non_finite"], 0, "{summary}");
    assert_eq!(summary["stamps_backwards"], 0, "{summary}");
    let names: Vec<&str> = summary["names"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(serde_json::Value::as_str)
        .collect();
    assert_eq!(names, ["A1", "A2", "A3", "A4", "A5", "A6", "A7"]);
    assert_eq!(summary["names_changed"], 0);
    assert_eq!(summary["frame_id"], "lbr_link_0");

    // The arm moved: some joint swept more than 0.2 rad, the TCP more than 10 cm.
    let (lo, hi) = (
        numbers(&summary["position_min"]),
        numbers(&summary["position_max"]),
    );
    assert_eq!((lo.len(), hi.len()), (7, 7), "{summary}");
    let sweep = lo.iter().zip(&hi).map(|(a, b)| b - a).fold(0.0, f64::max);
    assert!(sweep > 0.2, "largest joint sweep {sweep:.3} rad");
    let (tmin, tmax) = (numbers(&summary["tcp_min"]), numbers(&summary["tcp_max"]));
    assert_eq!((tmin.len(), tmax.len()), (3, 3), "{summary}");
    let travel = tmin
        .iter()
        .zip(&tmax)
        .map(|(a, b)| b - a)
        .fold(0.0, f64::max);
    assert!(travel > 0.1, "TCP travel {travel:.3} m");
    // Within the arm's workspace (reach 0.82 m from the shoulder at 0.36 m): the TCP's
    // bounding box inside |x|, |y| ≤ 0.9 m, 0 < z ≤ 1.3 m.
    assert!(
        tmin[0] >= -0.9 && tmax[0] <= 0.9 && tmin[1] >= -0.9 && tmax[1] <= 0.9,
        "{summary}"
    );
    assert!(tmin[2] > 0.0 && tmax[2] <= 1.3, "{summary}");

    // The last state heard is the arm's final pose as the rig recorded it (the last row of
    // trace.csv: the arm at rest after the retreat): TCP within 3 cm, joints within 0.05 rad.
    let row = last_trace_row(&out);
    let last_tcp = numbers(&summary["last_tcp"]);
    let tcp_err = ["tcp_x_m", "tcp_y_m", "tcp_z_m"]
        .iter()
        .zip(&last_tcp)
        .map(|(k, v)| (row[*k] - v).powi(2))
        .sum::<f64>()
        .sqrt();
    let last_q = numbers(&summary["last_positions"]);
    let q_err = (1..=7)
        .zip(&last_q)
        .map(|(i, v)| (row[&format!("q{i}_rad")] - v).abs())
        .fold(0.0, f64::max);
    println!(
        "heard {n} joint states and {poses} TCP poses; last TCP {last_tcp:?} m, {:.1} mm from the \
         rig's final TCP; last joints {q_err:.4} rad (max) from the rig's",
        tcp_err * 1e3
    );
    assert_eq!((last_tcp.len(), last_q.len()), (3, 7), "{summary}");
    // Effort is the measured joint torque: at rest it carries the arm's weight, so on the
    // shoulder (A2) and the elbow (A4) it is near the model's gravity torque at the last pose
    // (the rig's plant is another published model plus the gripper: 35 % + 3 N·m), where the
    // torque command (on top of the robot's own gravity compensation) is near zero.
    let effort = numbers(&summary["last_effort"]);
    assert_eq!(effort.len(), 7, "{summary}");
    let q = lbrgrasp_shared::model::JointVector::from_column_slice(&last_q);
    let g = lbrgrasp_shared::dynamics::gravity(&lbrgrasp_shared::Model::iiwa14(), &q);
    for j in [1, 3] {
        assert!(
            g[j].abs() > 5.0 && (effort[j] - g[j]).abs() < 0.35 * g[j].abs() + 3.0,
            "A{}: effort {:.2} N·m, gravity {:.2} N·m",
            j + 1,
            effort[j],
            g[j]
        );
    }
    assert!(
        tcp_err < 0.03,
        "last TCP {tcp_err:.3} m from the rig's final TCP"
    );
    assert!(
        q_err < 0.05,
        "last joints {q_err:.3} rad from the rig's final q"
    );
}

/// A network namespace with a veth pair to it, removed on drop.
struct Netns {
    name: String,
    host_if: String,
    host_ip: String,
    ns_ip: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl Netns {
    /// Namespace `lbrz<pid>`, veth `vzh<pid>` here and `vzn<pid>` there, 10.213.<k>.1/30 and
    /// .2/30 with k from the process id.
    fn create() -> Result<Self, String> {
        let uid = Command::new("id")
            .arg("-u")
            .output()
            .map_err(|e| format!("id: {e}"))?;
        if String::from_utf8_lossy(&uid.stdout).trim() != "0" {
            return Err("not root: network namespaces need CAP_NET_ADMIN".into());
        }
        if Command::new("ip").arg("-V").output().is_err() {
            return Err("the `ip` command (iproute2) is not installed".into());
        }
        let id = std::process::id() % 100_000;
        let k = 1 + id % 250;
        let ns = Self {
            name: format!("lbrz{id}"),
            host_if: format!("vzh{id}"),
            host_ip: format!("10.213.{k}.1"),
            ns_ip: format!("10.213.{k}.2"),
        };
        let ns_if = format!("vzn{id}");
        ip(&["netns", "add", &ns.name])?;
        // From here on Drop removes what exists.
        ip(&[
            "link",
            "add",
            &ns.host_if,
            "type",
            "veth",
            "peer",
            "name",
            &ns_if,
        ])?;
        ip(&["link", "set", &ns_if, "netns", &ns.name])?;
        ip(&[
            "addr",
            "add",
            &format!("{}/30", ns.host_ip),
            "dev",
            &ns.host_if,
        ])?;
        ip(&["link", "set", &ns.host_if, "up"])?;
        let inside = |args: &[&str]| {
            let mut a = vec!["netns", "exec", ns.name.as_str(), "ip"];
            a.extend_from_slice(args);
            ip(&a)
        };
        inside(&["addr", "add", &format!("{}/30", ns.ns_ip), "dev", &ns_if])?;
        inside(&["link", "set", &ns_if, "up"])?;
        inside(&["link", "set", "lo", "up"])?;
        Ok(ns)
    }

    fn link(&self, up: bool) {
        ip(&["link", "set", &self.host_if, if up { "up" } else { "down" }]).expect("link set");
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // Deleting the namespace deletes its veth end and with it the pair.
        let _ = ip(&["link", "del", &self.host_if]);
        let _ = ip(&["netns", "del", &self.name]);
    }
}

/// CA, the bridge's certificate (CN lbr-bridge, SAN the veth address here) and the vision
/// host's (CN lbr-vision, SAN the address in the namespace) in `dir`, made by
/// deploy/make-certificates.sh as deploy/bridge-certificates.md describes (valid 2 days).
fn certificates(dir: &Path, host_ip: &str, ns_ip: &str) {
    let script = repo_root().join("deploy").join("make-certificates.sh");
    let d = dir.to_string_lossy();
    let bridge_san = format!("IP:{host_ip},IP:127.0.0.1");
    let vision_san = format!("IP:{ns_ip},IP:127.0.0.1");
    for args in [
        vec!["ca", &d, "ca", "lbr-cell-ca"],
        vec!["host", &d, "ca", "bridge", "lbr-bridge", &bridge_san],
        vec!["host", &d, "ca", "vision", "lbr-vision", &vision_san],
    ] {
        let out = Command::new("bash")
            .arg(&script)
            .args(&args)
            .env("DAYS", "2")
            .output()
            .expect("bash runs");
        assert!(
            out.status.success(),
            "make-certificates.sh {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

/// The namespace and the TLS arguments of a run across it, or why not.
fn across_namespace(tag: &str) -> Result<(Netns, PathBuf, Vec<String>), String> {
    if Command::new("openssl").arg("version").output().is_err() {
        return Err("openssl is not installed, so no certificates can be made".into());
    }
    let ns = Netns::create()?;
    let certs = out_dir(&format!("{tag}-certs"));
    certificates(&certs, &ns.host_ip, &ns.ns_ip);
    let endpoint = format!("tls/{}:{}", ns.host_ip, free_port());
    let mut args = zenoh_args(&endpoint);
    args.extend([
        "--zenoh-tls-dir".into(),
        certs.display().to_string(),
        "--vision-netns".into(),
        ns.name.clone(),
    ]);
    Ok((ns, certs, args))
}

#[test]
#[ignore = "builds zenoh: make test-zenoh"]
fn the_stand_in_in_another_namespace_drives_a_grasp_over_tls() {
    let (ns, _certs, link) = match across_namespace("netns") {
        Ok(x) => x,
        Err(why) => {
            eprintln!("skipped: {why}");
            return;
        }
    };
    let bin = zenoh_binaries();
    let out = out_dir("netns");
    let mut args = trial("orange drill", "linear", 1);
    args.extend(link);
    let (lines, result) = Rig::start(&bin, &out, &args).finish();
    assert_grasped(&result, &lines);
    let bridge = bridge_counters(&out);
    assert!(counter(&bridge, "detections") > 10, "{bridge}");
    let config = std::fs::read_to_string(out.join("bridge.toml")).expect("bridge.toml");
    assert!(
        config.contains(&format!("tls/{}", ns.host_ip)) && config.contains("enabled = true"),
        "{config}"
    );
    drop(ns);
}

#[test]
#[ignore = "builds zenoh: make test-zenoh"]
fn a_partition_mid_approach_hovers_and_resumes_when_the_link_returns() {
    let (ns, _certs, link) = match across_namespace("partition") {
        Ok(x) => x,
        Err(why) => {
            eprintln!("skipped: {why}");
            return;
        }
    };
    let bin = zenoh_binaries();
    let out = out_dir("partition");
    // A slow conveyor: the approach takes long enough to cut the link in the middle of it.
    let mut args = trial("orange drill", "linear", 1);
    args.extend(link);
    let mut rig = Rig::start(&bin, &out, &args);
    let approach = rig
        .wait_for("planner: Approach")
        .expect("the planner approaches");
    // Cut the link for 2 s (the planner's track is lost after 0.5 s without a pose and the
    // task fails after 3 s lost: the partition must be answered by hovering, not by moving).
    ns.link(false);
    std::thread::sleep(Duration::from_secs(2));
    ns.link(true);
    let (lines, result) = rig.finish();
    let t_approach = scene_time(&approach).expect("scene time");
    let hover = lines
        .iter()
        .find(|l| l.contains("object lost, hovering"))
        .unwrap_or_else(|| panic!("no hover on stale poses:\n{}", lines.join("\n")));
    let t_hover = scene_time(hover).expect("scene time");
    assert!(t_hover > t_approach, "{hover}");
    // No close was attempted while the poses were stale: the first close comes after the
    // planner saw the object again.
    let closes: Vec<f64> = lines
        .iter()
        .filter(|l| l.contains("gripper_command: close"))
        .filter_map(|l| scene_time(l))
        .collect();
    let seen_again = lines
        .iter()
        .filter_map(|l| scene_time(l).map(|t| (t, l)))
        .find(|(t, l)| *t > t_hover && l.contains("planner:") && !l.contains("hovering"))
        .map(|(t, _)| t);
    if let Some(first_close) = closes.iter().copied().find(|t| *t > t_hover) {
        assert!(
            seen_again.is_some_and(|t| t <= first_close),
            "closed at {first_close} s while hovering\n{}",
            lines.join("\n")
        );
    }
    assert_grasped(&result, &lines);
    drop(ns);
}

/// Every pose → segment latency (ms) of the trials under a campaign folder.
fn campaign_latencies(dir: &Path) -> Vec<f64> {
    let mut all = Vec::new();
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let file = entry.path().join("pose_to_segment.json");
        let Ok(text) = std::fs::read_to_string(&file) else {
            continue;
        };
        let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
        all.extend(
            v["pose_to_segment_ms"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(serde_json::Value::as_f64),
        );
    }
    all
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn run_campaign(bin: &Path, out: &Path, extra: &[String]) -> serde_json::Value {
    let status = Command::new(bin.join("lbr-hil"))
        .current_dir(repo_root())
        .args([
            "campaign", "--trials", "10", "--seed", "1", "--clock", "realtime",
        ])
        .args(["--quality-window-ms", "500", "--json"])
        .arg("--out")
        .arg(out)
        .arg("--bin-dir")
        .arg(bin)
        .arg("--config-dir")
        .arg(repo_root().join("config"))
        .args(extra)
        .stdout(Stdio::null())
        .status()
        .expect("lbr-hil campaign runs");
    assert!(
        status.success(),
        "campaign in {} did not run",
        out.display()
    );
    let text = std::fs::read_to_string(out.join("campaign.json")).expect("campaign.json");
    serde_json::from_str(&text).expect("campaign JSON")
}

/// The figures of one campaign: success rate, trials, latency p50/p99.
fn campaign_figures(name: &str, campaign: &serde_json::Value, dir: &Path) -> serde_json::Value {
    let mut lat = campaign_latencies(dir);
    lat.sort_by(f64::total_cmp);
    let (p50, p99) = (percentile(&lat, 0.5), percentile(&lat, 0.99));
    println!(
        "{name}: success rate {}, pose→segment latency p50 {p50:.1} ms p99 {p99:.1} ms (n = {})",
        campaign["success_rate"],
        lat.len()
    );
    serde_json::json!({
        "transport": name,
        "success_rate": campaign["success_rate"],
        "trials": campaign["trials"],
        "pose_to_segment_ms": { "p50": p50, "p99": p99, "n": lat.len() },
    })
}

/// `make campaign-zenoh`: the campaign's first 10 trials (seed 1, wall clock) with the
/// stand-in in another network namespace over zenoh with TLS and access control, then the same
/// 10 trials with the in-process stand-in on iceoryx2; success rates and pose → segment latency
/// (capture of the pose to the planner's status of the first segment planned to it) of each.
/// Writes the figures to `$LBR_ZENOH_CAMPAIGN_JSON` (default: the target folder).
#[test]
#[ignore = "a 20-trial wall-clock campaign: make campaign-zenoh"]
fn campaign_over_zenoh_across_a_namespace_against_iceoryx2() {
    let (ns, _certs, link) = match across_namespace("campaign") {
        Ok(x) => x,
        Err(why) => {
            eprintln!("skipped: {why}");
            return;
        }
    };
    let bin = zenoh_binaries();
    let zdir = out_dir("campaign-zenoh");
    let zenoh = run_campaign(&bin, &zdir, &link);
    drop(ns);
    let idir = out_dir("campaign-ipc");
    let ipc = run_campaign(&bin, &idir, &[]);
    let figures = serde_json::json!({
        "trials": 10,
        "seed": 1,
        "clock": "realtime",
        "zenoh": campaign_figures("zenoh (TLS, stand-in in another network namespace)", &zenoh, &zdir),
        "iceoryx2": campaign_figures("iceoryx2 (in-process stand-in)", &ipc, &idir),
    });
    let path = std::env::var_os("LBR_ZENOH_CAMPAIGN_JSON")
        .map_or_else(|| target_dir().join("campaign-zenoh.json"), PathBuf::from);
    std::fs::write(&path, serde_json::to_string_pretty(&figures).expect("json"))
        .expect("write figures");
    println!("figures: {}", path.display());
}
