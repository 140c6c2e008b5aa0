//! `lbr-hil soak --minutes M [--seed S] [--json] [--bin-dir D] [--config-dir C]`: grasp after
//! grasp on the full rig with random faults per trial ([`crate::runs::soak`]). Progress per trial on
//! stderr; the counts on stdout (JSON with `--json`), also in `<dir>/soak.{json,txt}`. Exit 0
//! when the soak ran healthy (no safety stop, no FRI session loss, no process crash; grasp
//! failures are counted, not fatal), 1 when it did not, 2 when it could not run.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::cli::rig_args::{out_dir, stop_flag, TrialArgs};
use crate::runs::soak::{run_soak, FaultRanges, SoakSpec};
use crate::world::scene::MotionKind;

/// Arguments of `soak`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Wall-time budget in minutes; a new trial starts while the elapsed time is below it.
    #[arg(long)]
    pub minutes: f64,
    /// Seed of trial 0 (trial i uses seed + i for the scene, vision and faults).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print the counts as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Stop after this many trials even if time is left.
    #[arg(long)]
    pub max_trials: Option<usize>,
    /// Motions to cycle through, comma-separated (default: all five, moving first).
    #[arg(long, value_delimiter = ',')]
    pub motions: Vec<String>,
    /// Largest FRI datagram loss per direction in % (drawn 0..=this per trial).
    #[arg(long, default_value_t = 2.0)]
    pub max_loss_pct: f64,
    /// Largest monitoring datagram jitter in ms (drawn 0..=this per trial).
    #[arg(long, default_value_t = 0.5)]
    pub max_jitter_ms: f64,
    /// Soak folder (default: target/hil/soak-<unix seconds>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Trial time limit, the robot's quality window, binaries, configuration, robot thread.
    #[command(flatten)]
    pub trial: TrialArgs,
}

/// Runs `lbr-hil soak`.
pub fn run(a: Args) -> ExitCode {
    let usage = |why: &str| {
        eprintln!("lbr-hil soak: {why}");
        ExitCode::from(2)
    };
    if !(a.minutes.is_finite() && a.minutes > 0.0) {
        return usage("--minutes must be > 0");
    }
    if !a.trial.timeout_ok() {
        return usage("--timeout-s must be > 0");
    }
    if !((0.0..=100.0).contains(&a.max_loss_pct) && a.max_jitter_ms.is_finite())
        || a.max_jitter_ms < 0.0
    {
        return usage("--max-loss-pct must be in 0..=100 and --max-jitter-ms ≥ 0");
    }
    if a.max_trials == Some(0) {
        return usage("--max-trials must be ≥ 1");
    }
    let motions = if a.motions.is_empty() {
        crate::runs::campaign::MOTION_ORDER.to_vec()
    } else {
        match a
            .motions
            .iter()
            .map(|m| m.parse::<MotionKind>())
            .collect::<Result<Vec<_>, _>>()
        {
            Ok(m) => m,
            Err(e) => return usage(&format!("--motions: {e}")),
        }
    };
    if a.trial.vision.vision_transport != crate::cli::rig_args::VisionTransportArg::Ipc {
        eprintln!("lbr-hil soak: runs the in-process vision stand-in only (no --vision-transport)");
        return ExitCode::from(2);
    }
    let paths = match a.trial.rig.paths() {
        Ok(p) => p,
        Err(e) => return usage(&e.to_string()),
    };
    let spec = SoakSpec {
        minutes: a.minutes,
        max_trials: a.max_trials,
        seed: a.seed,
        motions,
        faults: FaultRanges {
            loss_pct_max: a.max_loss_pct,
            jitter_ms_max: a.max_jitter_ms,
            ..FaultRanges::default()
        },
        timeout_s: a.trial.timeout_s,
        dir: out_dir(a.out, "soak"),
        robot_priority: a.trial.rig.robot_priority(),
        quality_window_ms: a.trial.quality_window_ms,
        plant: a.trial.plant,
        clock: a.trial.clock,
    };
    let stop = stop_flag();
    let mut progress = |line: &str| eprintln!("{line}");
    match run_soak(&paths, &spec, &stop, &mut progress) {
        Err(e) => usage(&e.to_string()),
        Ok(s) => {
            eprint!("{}", s.text());
            eprintln!("soak folder: {}", spec.dir.display());
            if a.json {
                println!("{}", s.to_json());
            } else {
                print!("{}", s.text());
            }
            if s.trials > 0 && s.healthy() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
    }
}
