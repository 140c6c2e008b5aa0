//! `lbr-controller`: argument parsing and wiring only; the logic lives in the library
//! (`lbrgrasp_controller::host` for the host side, the no_std core for the cycle).
//!
//! `--lockstep <ADDR>` is for the HIL test rig only, never on a real robot: the controller then
//! takes simulated time from the rig (`lbrgrasp_controller::host::lockstep`) and says so in one
//! start-up line on stderr.
use clap::Parser;
use lbrgrasp_controller::host::config::{File, DEFAULT_CONFIG_SOURCE};
use lbrgrasp_controller::host::rt::RtMode;
use lbrgrasp_controller::host::run::{run, Options};
use lbrgrasp_shared::Model;
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Hard-real-time FRI computed-torque controller for the KUKA LBR iiwa 14 R820.
///
/// Answers the robot's FRI messages with computed torque along the trajectory segments the
/// planner publishes, and publishes its state. Runs from any directory: the robot model is
/// built in (the iiwa 14 R820 kinematics, inertials and datasheet limits) and the default
/// configuration is embedded. On SIGINT/SIGTERM it holds the arm and keeps answering until the
/// robot leaves COMMANDING_ACTIVE (at most stop.timeout_s), then prints its exit summary as one
/// JSON line on stderr.
#[derive(Parser, Debug)]
#[command(version, after_help = DEFAULTS_HELP)]
struct Args {
    /// The robot controller's address (KONI), e.g. 192.170.10.2:30200; replies go to the sender
    /// of the last datagram; datagrams from any other address are dropped and counted.
    #[arg(long)]
    robot: SocketAddr,
    /// Local UDP port to bind.
    #[arg(long, default_value_t = 30200)]
    port: u16,
    /// Local IP to bind.
    #[arg(long, default_value = "0.0.0.0")]
    bind: IpAddr,
    /// Real-time set-up: require (needs --cpu; exit if any step is not permitted), try (warn),
    /// off. It locks memory, holds /dev/cpu_dma_latency at 0 while running, pins the RT thread to
    /// --cpu and runs it SCHED_FIFO.
    #[arg(long, default_value = "try")]
    rt: RtMode,
    /// SCHED_FIFO priority of the RT thread (1..=98).
    #[arg(long, default_value_t = 80)]
    priority: i32,
    /// CPU core to pin the RT thread to (only that thread; the process and its helper threads
    /// stay on the CPUs they were started on).
    #[arg(long)]
    cpu: Option<usize>,
    /// Configuration file (TOML); replaces the embedded default configuration
    /// (config/controller.toml of the repository, built into the binary).
    #[arg(long)]
    config: Option<PathBuf>,
    /// iceoryx2 service prefix (overrides `ipc.prefix` of the config file).
    #[arg(long)]
    ipc_prefix: Option<String>,
    /// Run without iceoryx2 (hold only; for FRI-side tests).
    #[arg(long)]
    no_ipc: bool,
    /// For the HIL test rig only, never on a real robot: run on the rig's simulated clock, whose
    /// lockstep UDP socket is at ADDR (loopback only). The FRI receive timeout becomes a 5 s
    /// wall-clock bound (simulated time stands still while the rig waits, and one datagram is
    /// one send period of it), and one IPC thread answers the rig's ticks: segments into the
    /// slot, the state of that tick, then done.
    #[arg(long, value_name = "ADDR", value_parser = loopback_addr, conflicts_with = "no_ipc")]
    lockstep: Option<SocketAddr>,
}

/// A socket address on loopback (the lockstep rig runs on this host).
fn loopback_addr(s: &str) -> Result<SocketAddr, String> {
    let a: SocketAddr = s.parse().map_err(|e| format!("{e}"))?;
    if a.ip().is_loopback() {
        Ok(a)
    } else {
        Err(format!(
            "{a} is not a loopback address (lockstep is for the test rig on this host)"
        ))
    }
}

fn main() {
    let args = Args::parse();
    match real_main(&args) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("lbr-controller: {e}");
            std::process::exit(2);
        }
    }
}

/// Where the defaults come from, shown after the options in `--help`.
const DEFAULTS_HELP: &str = "Defaults: the configuration is config/controller.toml, embedded in \
the binary (--config replaces it); the robot model is the built-in iiwa 14 R820; the iceoryx2 \
service prefix is the configuration's ipc.prefix (--ipc-prefix overrides it).";

fn real_main(args: &Args) -> Result<i32, Box<dyn std::error::Error>> {
    let file = File::load(args.config.as_deref())?;
    let mut settings = file.resolve(&Model::iiwa14())?;
    if let Some(p) = &args.ipc_prefix {
        settings.prefix = p.clone();
    }
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    let opts = Options {
        robot: args.robot,
        bind: SocketAddr::new(args.bind, args.port),
        rt: args.rt,
        priority: args.priority,
        cpu: args.cpu,
        no_ipc: args.no_ipc,
        lockstep: args.lockstep,
    };
    let source = args.config.as_ref().map_or_else(
        || DEFAULT_CONFIG_SOURCE.to_string(),
        |p| p.display().to_string(),
    );
    eprintln!(
        "lbr-controller: listening on {} for robot {} (prefix {}, configuration {source})",
        opts.bind, opts.robot, settings.prefix
    );
    if let Some(rig) = opts.lockstep {
        eprintln!(
            "lbr-controller: LOCKSTEP clock: simulated time from the test rig at {rig} (never on \
             a real robot)"
        );
    }
    let summary = run(&opts, &settings, stop)?;
    if summary.stop_timed_out {
        eprintln!(
            "lbr-controller: the robot was still in COMMANDING_ACTIVE {} s after the stop \
             request (stop.timeout_s); exiting anyway",
            settings.stop_timeout_s
        );
    }
    eprint!("{}", summary.report());
    Ok(if summary.stopped_at_rest && !summary.stop_timed_out {
        0
    } else {
        1
    })
}
