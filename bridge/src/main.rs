//! `lbr-bridge`: joins this host's iceoryx2 services to zenoh, ROS 2 (rmw_zenoh, Jazzy)
//! compatible on the wire. Read-only telemetry goes out; operator commands and vision
//! detections come in, checked; nothing that moves the arm directly is bridged.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use clap::Parser;
use lbrgrasp_bridge::bridge::Bridge;
use lbrgrasp_bridge::config::{BridgeConfig, DEFAULT_CONFIG_SOURCE};

/// Joins this host's iceoryx2 services to zenoh as ROS 2 topics (rmw_zenoh, ROS 2 Jazzy).
///
/// Out: /lbr/joint_states, /lbr/tcp_pose, /lbr/status, /lbr/vision_query, /lbr/command_answer.
/// In: /lbr/command and vision detections (vision_msgs/msg/Detection3DArray). Bad samples are
/// dropped and counted; the counters are printed periodically and at exit. Stops on SIGINT or
/// SIGTERM.
#[derive(Parser, Debug)]
#[command(name = "lbr-bridge", version)]
struct Args {
    #[arg(long, help = format!("Configuration file (TOML; omitted keys take the defaults of {DEFAULT_CONFIG_SOURCE})"))]
    config: Option<PathBuf>,
    /// iceoryx2 service prefix (overrides the file's `prefix`).
    #[arg(long)]
    prefix: Option<String>,
    /// Check the configuration (including the listen policy), print what would be opened and
    /// exit.
    #[arg(long)]
    check: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let mut cfg = match BridgeConfig::load(args.config.as_deref()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("lbr-bridge: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(p) = args.prefix {
        cfg.prefix = p;
    }
    eprintln!(
        "lbr-bridge: {} mode, listen {:?}, connect {:?}, ROS domain {}, iceoryx2 prefix {:?}, \
         TLS {}, access control {}",
        cfg.zenoh.mode.as_str(),
        cfg.zenoh.listen,
        cfg.zenoh.connect,
        cfg.ros.domain_id,
        cfg.prefix,
        if cfg.tls.is_set() { "on" } else { "off" },
        if cfg.access.enabled { "on" } else { "off" },
    );
    if args.check {
        return ExitCode::SUCCESS;
    }
    let mut bridge = match Bridge::open(cfg) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("lbr-bridge: {e}");
            return ExitCode::FAILURE;
        }
    };
    eprintln!("lbr-bridge: joint states on {}", bridge.joint_states_key());
    bridge.run(&AtomicBool::new(false));
    eprintln!("lbr-bridge: exit counters: {}", bridge.counters().line());
    ExitCode::SUCCESS
}
