//! The vision stand-in over zenoh (`run --vision-transport zenoh`): `lbr-bridge` and the
//! stand-in (`lbr-hil vision`, or another program such as the Python example) as two more
//! child processes, and the truth feed from the scene to the stand-in's stdin.
//!
//! The bridge gets a configuration of the run's own (`bridge.toml` in the report folder): the
//! run's iceoryx2 prefix, listening on the run's endpoint (default `tcp/127.0.0.1:7447`) and,
//! with a TLS folder, mutual TLS and access control. The stand-in connects to that endpoint —
//! optionally from inside a network namespace (`ip netns exec`), so its poses cross a real
//! network stack — and rebuilds the scene from the trial's seed; every [`FEED_PERIOD`] the rig
//! writes a [`truth`](crate::world::vision::truth) line of the scene to its stdin.
//!
//! Only the wall clock: delivery over a network is not part of the lockstep schedule, so a
//! lockstep trial with this transport is refused ([`ZenohVisionError::Lockstep`]).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ChildStdin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::rig::children::{ChildError, ChildProc};
use crate::rig::paths::RigPaths;
use crate::world::scene::{MotionKind, ObjectKind, Scene};
use crate::world::vision::truth::{encode_line, line_of};
use crate::world::vision::{SceneClock, VisionIpc, VisionIpcError, VisionIpcStats};

/// Period of the truth feed (the camera runs at 30 Hz; a held object moves < 1 mm per period).
pub const FEED_PERIOD: Duration = Duration::from_millis(10);
/// Longest wait for the bridge to open its session and services.
const BRIDGE_STARTUP: Duration = Duration::from_secs(30);
/// SIGTERM → SIGKILL grace of the two processes.
const GRACE: Duration = Duration::from_secs(3);

/// How the vision stand-in reaches the planner.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum VisionTransport {
    /// In the rig's process, on iceoryx2 (`vision/query`, `vision/object_pose`).
    #[default]
    Ipc,
    /// Its own process on zenoh, through `lbr-bridge`.
    Zenoh(ZenohVisionSpec),
}

impl VisionTransport {
    /// `ipc` or `zenoh`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Ipc => "ipc",
            Self::Zenoh(_) => "zenoh",
        }
    }
}

/// The zenoh transport's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ZenohVisionSpec {
    /// Where the bridge listens and the stand-in connects (`tcp/127.0.0.1:7447` by default;
    /// anything off loopback must be `tls/` with a TLS folder).
    pub endpoint: String,
    /// Folder with `ca.pem`, `bridge.pem`/`bridge.key` and `vision.pem`/`vision.key`
    /// (common name `lbr-vision`): mutual TLS and access control on the bridge.
    pub tls_dir: Option<PathBuf>,
    /// Network namespace to run the stand-in in (`ip netns exec <name> …`).
    pub netns: Option<String>,
    /// Another stand-in program and its first arguments (default: `lbr-hil vision`); the
    /// rig's arguments (`--object … --connect …`) follow.
    pub program: Option<Vec<String>>,
    /// Flood arrays per second of unasked-for detections (0 = none).
    pub flood_hz: f64,
}

impl Default for ZenohVisionSpec {
    fn default() -> Self {
        Self {
            endpoint: DEFAULT_ENDPOINT.into(),
            tls_dir: None,
            netns: None,
            program: None,
            flood_hz: 0.0,
        }
    }
}

/// The default endpoint: where ROS 2 tools on this host (rmw_zenoh) look for a router.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Why the zenoh stand-in could not start.
#[derive(Debug, thiserror::Error)]
pub enum ZenohVisionError {
    /// A lockstep trial asked for this transport.
    #[error(
        "--vision-transport zenoh runs on the wall clock only (network delivery is not part of \
         the lockstep schedule): use --clock realtime"
    )]
    Lockstep,
    /// A process did not start.
    #[error(transparent)]
    Child(#[from] ChildError),
    /// A file of the run could not be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The bridge exited or did not come up.
    #[error("lbr-bridge did not start: {0}")]
    Bridge(String),
}

/// What the trial's stand-in process is started with.
pub struct ZenohVisionRun<'a> {
    /// Binaries.
    pub paths: &'a RigPaths,
    /// The transport's settings.
    pub spec: &'a ZenohVisionSpec,
    /// The run's iceoryx2 prefix.
    pub prefix: &'a str,
    /// Report folder (logs, `bridge.toml`).
    pub out_dir: &'a Path,
    /// The scene configuration file.
    pub scene_config: PathBuf,
    /// The trial's target, motion, resolved speed and seed (the scene is rebuilt from them).
    pub object: ObjectKind,
    /// How it moves.
    pub motion: MotionKind,
    /// The speed the rig's scene was built with (`None` = drawn from the seed).
    pub speed_mps: Option<f64>,
    /// The trial's seed.
    pub seed: u64,
}

/// A running stand-in: the bridge, the stand-in process and the feed thread.
pub struct ZenohVision {
    bridge: ChildProc,
    vision: ChildProc,
    stop: Arc<AtomicBool>,
    feeder: Option<JoinHandle<()>>,
}

/// The in-process or the zenoh stand-in of a trial.
pub enum VisionRunning {
    /// In the rig's process.
    Ipc(VisionIpc),
    /// Two child processes.
    Zenoh(Box<ZenohVision>),
}

impl VisionRunning {
    /// Stops the stand-in; its counters, and for zenoh the bridge's and stand-in's last words.
    pub fn stop(self) -> (Result<VisionIpcStats, VisionIpcError>, Option<String>) {
        match self {
            Self::Ipc(v) => (v.stop(), None),
            Self::Zenoh(z) => {
                let (stats, text) = z.stop();
                (Ok(stats), Some(text))
            }
        }
    }
}

/// The run's `bridge.toml`: prefix, listen endpoint, and TLS + access control with a TLS
/// folder (the operator may command from loopback as shipped).
pub fn bridge_toml(prefix: &str, spec: &ZenohVisionSpec) -> String {
    let mut t = format!(
        "prefix = \"{prefix}\"\n[zenoh]\nlisten = [\"{}\"]\n",
        spec.endpoint
    );
    if let Some(dir) = &spec.tls_dir {
        let p = |f: &str| dir.join(f).display().to_string();
        t.push_str(&format!(
            "[tls]\nroot_ca_certificate = \"{}\"\ncertificate = \"{}\"\nprivate_key = \"{}\"\n\
             mutual = true\n[access]\nenabled = true\n",
            p("ca.pem"),
            p("bridge.pem"),
            p("bridge.key")
        ));
    }
    t
}

/// The stand-in's command line: program (netns wrapper, then the program) and arguments.
fn vision_command(
    run: &ZenohVisionRun<'_>,
    origin_ns: u64,
) -> Result<Vec<String>, ZenohVisionError> {
    let spec = run.spec;
    let mut cmd: Vec<String> = Vec::new();
    if let Some(ns) = &spec.netns {
        cmd.extend(["ip".into(), "netns".into(), "exec".into(), ns.clone()]);
    }
    match &spec.program {
        Some(p) => cmd.extend(p.iter().cloned()),
        None => {
            let hil = run
                .paths
                .binary("lbr-hil")
                .map_err(|e| ZenohVisionError::Bridge(e.to_string()))?;
            cmd.extend([hil.display().to_string(), "vision".into()]);
        }
    }
    cmd.extend([
        "--scene-config".into(),
        run.scene_config.display().to_string(),
        "--object".into(),
        run.object.phrase().into(),
        "--motion".into(),
        run.motion.name().into(),
        "--seed".into(),
        run.seed.to_string(),
        "--origin-ns".into(),
        origin_ns.to_string(),
        "--connect".into(),
        spec.endpoint.clone(),
    ]);
    if let Some(s) = run.speed_mps {
        // `{:?}` prints the shortest text that reads back as the same f64.
        cmd.extend(["--speed".into(), format!("{s:?}")]);
    }
    if let Some(dir) = &spec.tls_dir {
        for (flag, file) in [
            ("--tls-ca", "ca.pem"),
            ("--tls-cert", "vision.pem"),
            ("--tls-key", "vision.key"),
        ] {
            cmd.extend([flag.into(), dir.join(file).display().to_string()]);
        }
    }
    if spec.flood_hz > 0.0 {
        cmd.extend(["--flood-hz".into(), format!("{:?}", spec.flood_hz)]);
    }
    Ok(cmd)
}

/// Waits until the bridge has opened its session and services (its "joint states on" line).
fn wait_for_bridge(bridge: &mut ChildProc) -> Result<(), ZenohVisionError> {
    let start = Instant::now();
    loop {
        let log = std::fs::read_to_string(bridge.stderr_path()).unwrap_or_default();
        if log.contains("joint states on") {
            return Ok(());
        }
        if let Some(code) = bridge.exited() {
            return Err(ZenohVisionError::Bridge(format!(
                "exited (code {code:?}): {}",
                bridge.stderr_tail(3)
            )));
        }
        if start.elapsed() > BRIDGE_STARTUP {
            return Err(ZenohVisionError::Bridge(format!(
                "no session after {} s: {}",
                BRIDGE_STARTUP.as_secs(),
                bridge.stderr_tail(3)
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

impl ZenohVision {
    /// Starts the bridge, waits for it, starts the stand-in and the feed.
    ///
    /// # Errors
    /// [`ZenohVisionError`] when a process does not start or the bridge does not come up.
    pub fn start(
        run: &ZenohVisionRun<'_>,
        scene: Arc<Mutex<Scene>>,
        clock: SceneClock,
    ) -> Result<Self, ZenohVisionError> {
        let toml_path = run.out_dir.join("bridge.toml");
        std::fs::write(&toml_path, bridge_toml(run.prefix, run.spec)).map_err(|source| {
            ZenohVisionError::Io {
                path: toml_path.clone(),
                source,
            }
        })?;
        let bridge_bin = run
            .paths
            .binary("lbr-bridge")
            .map_err(|e| ZenohVisionError::Bridge(e.to_string()))?;
        let mut bridge = ChildProc::spawn(
            "bridge",
            &bridge_bin,
            &["--config".into(), toml_path.display().to_string()],
            run.out_dir,
            GRACE,
        )?;
        wait_for_bridge(&mut bridge)?;
        let cmd = vision_command(run, clock.origin_ns)?;
        let Some((program, args)) = cmd.split_first() else {
            return Err(ZenohVisionError::Bridge("empty stand-in command".into()));
        };
        let (vision, stdin) =
            ChildProc::spawn_piped("vision", Path::new(program), args, run.out_dir, GRACE)?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let feeder = std::thread::Builder::new()
            .name("truth-feed".into())
            .spawn(move || feed(stdin, &scene, &clock, &flag))
            .ok();
        Ok(Self {
            bridge,
            vision,
            stop,
            feeder,
        })
    }

    /// Ends the feed (the stand-in sees end of file and exits), stops both processes and reads
    /// the stand-in's counters from its last line.
    pub fn stop(mut self) -> (VisionIpcStats, String) {
        self.stop.store(true, Ordering::Release);
        if let Some(f) = self.feeder.take() {
            let _ = f.join();
        }
        let _ = self.vision.wait_exit(GRACE);
        self.vision.stop();
        self.bridge.stop();
        let vision_log = std::fs::read_to_string(self.vision.stderr_path()).unwrap_or_default();
        let bridge_log = std::fs::read_to_string(self.bridge.stderr_path()).unwrap_or_default();
        let stats = parse_vision_counters(&vision_log).unwrap_or_default();
        let last = |log: &str, marker: &str| {
            log.lines()
                .rev()
                .find(|l| l.contains(marker))
                .unwrap_or("(no counters)")
                .to_string()
        };
        let text = format!(
            "{}; {}",
            last(&bridge_log, "exit counters"),
            last(&vision_log, "exit counters")
        );
        (stats, text)
    }
}

impl Drop for ZenohVision {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(f) = self.feeder.take() {
            let _ = f.join();
        }
    }
}

/// Writes a truth line every [`FEED_PERIOD`] until `stop` or the pipe breaks (the stand-in
/// has gone).
fn feed(mut stdin: ChildStdin, scene: &Mutex<Scene>, clock: &SceneClock, stop: &AtomicBool) {
    while !stop.load(Ordering::Acquire) {
        let t = clock.now_s();
        let line = {
            let guard = scene.lock().unwrap_or_else(|p| p.into_inner());
            line_of(&guard, t, clock.to_monotonic_ns(t))
        };
        let mut text = encode_line(&line);
        text.push('\n');
        if stdin.write_all(text.as_bytes()).is_err() {
            return;
        }
        std::thread::sleep(FEED_PERIOD);
    }
}

/// The stand-in's exit counters (`lbr-hil vision: exit counters: {json}`) as the in-process
/// stand-in's; `None` without that line (another program, or it was killed).
pub fn parse_vision_counters(log: &str) -> Option<VisionIpcStats> {
    let json = log
        .lines()
        .rev()
        .find_map(|l| l.split_once("lbr-hil vision: exit counters: ").map(|x| x.1))?;
    let v: serde_json::Value = serde_json::from_str(json).ok()?;
    let n = |k: &str| v.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
    Some(VisionIpcStats {
        queries: n("queries"),
        rejected_queries: n("bad_queries"),
        unknown_phrases: n("unknown_phrases"),
        not_detected: n("not_detected"),
        published: n("published"),
        invalid_poses: n("invalid_poses"),
        transfer_errors: n("transfer_errors"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bridge_config_listens_where_asked_and_closes_with_tls() {
        let plain = bridge_toml("p1", &ZenohVisionSpec::default());
        assert!(
            plain.contains("listen = [\"tcp/127.0.0.1:7447\"]"),
            "{plain}"
        );
        assert!(!plain.contains("[tls]"));
        let tls = bridge_toml(
            "p1",
            &ZenohVisionSpec {
                endpoint: "tls/10.0.0.1:7447".into(),
                tls_dir: Some(PathBuf::from("/certs")),
                ..ZenohVisionSpec::default()
            },
        );
        assert!(
            tls.contains("enabled = true") && tls.contains("/certs/bridge.key"),
            "{tls}"
        );
    }

    #[test]
    fn zenoh_on_the_lockstep_clock_is_refused_with_the_reason() {
        use crate::cli::rig_args::{VisionArgs, VisionTransportArg};
        use crate::rig::Clock;
        let mut a = VisionArgs {
            vision_transport: VisionTransportArg::Zenoh,
            zenoh_endpoint: DEFAULT_ENDPOINT.into(),
            zenoh_tls_dir: None,
            vision_netns: Some("ns1".into()),
            vision_program: Some("python3 node.py".into()),
            vision_flood_hz: 0.0,
        };
        let e = a.transport(Clock::Lockstep).expect_err("refused");
        assert!(e.contains("--clock realtime"), "{e}");
        let Ok(VisionTransport::Zenoh(z)) = a.transport(Clock::Realtime) else {
            panic!("zenoh on the wall clock");
        };
        assert_eq!(z.endpoint, "tcp/127.0.0.1:7447");
        assert_eq!(z.program, Some(vec!["python3".into(), "node.py".into()]));
        a.vision_transport = VisionTransportArg::Ipc;
        assert_eq!(a.transport(Clock::Lockstep), Ok(VisionTransport::Ipc));
    }

    #[test]
    fn the_counters_line_is_read_back_and_garbage_is_none() {
        let log = "lbr-hil vision: query on x\nlbr-hil vision: exit counters: \
                   {\"queries\":3,\"bad_queries\":1,\"published\":90}\n";
        let s = parse_vision_counters(log).expect("counters");
        assert_eq!((s.queries, s.rejected_queries, s.published), (3, 1, 90));
        assert_eq!(parse_vision_counters("exit counters: {"), None);
        assert_eq!(parse_vision_counters(""), None);
    }
}
