//! `lbr-hil run`: one grasp-and-place trial on the full rig ([`crate::rig`]), progress on
//! stdout, a final `RESULT …` line, exit 0 on grasp + place, 1 on a failed trial, 2 when the rig
//! cannot start (missing binary, bad config).

use std::path::PathBuf;
use std::process::ExitCode;

use crate::cli::rig_args::{stop_flag, unix_secs, SceneArgs, TrialArgs};
use crate::rig::{run_trial, TrialResult, TrialSpec};
use crate::runs::campaign::yes;
use crate::world::scene::{MotionKind, ObjectKind};

/// Arguments of `run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Object, motion, speed, seed.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// An obstacle in the cell: `post` (a vertical capsule between the pick area and the place
    /// box; `[scene.post]` of config/scene.toml, or the built-in one).
    #[arg(long)]
    pub obstacle: Option<String>,
    /// Report folder (default: target/hil/<run-id>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Trial time limit, the robot's quality window, binaries, configuration, robot thread.
    #[command(flatten)]
    pub trial: TrialArgs,
}

/// Run id: `<object>-<motion>-s<seed>-<unix seconds>`.
fn run_id(object: ObjectKind, motion: MotionKind, seed: u64) -> String {
    let secs = unix_secs();
    format!(
        "{}-{}-s{seed}-{secs}",
        object.phrase().replace(' ', "-"),
        motion.name().replace(' ', "-")
    )
}

/// The trial's object, motion and obstacle from the arguments, or the message of the first bad
/// one.
fn parse_scene_args(a: &Args) -> Result<(ObjectKind, MotionKind, bool), String> {
    let (object, motion) = a.scene.parse()?;
    let obstacle_post = match a.obstacle.as_deref() {
        None => false,
        Some("post") => true,
        Some(other) => {
            return Err(format!(
                "--obstacle: unknown obstacle \"{other}\" (known: post)"
            ))
        }
    };
    Ok((object, motion, obstacle_post))
}

/// Runs `lbr-hil run`.
pub fn run(a: Args) -> ExitCode {
    let (object, motion, obstacle_post) = match parse_scene_args(&a) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("lbr-hil run: {e}");
            return ExitCode::from(2);
        }
    };
    if !a.trial.timeout_ok() {
        eprintln!("lbr-hil run: --timeout-s must be > 0 s");
        return ExitCode::from(2);
    }
    let vision = match a.trial.vision.transport(a.trial.clock) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("lbr-hil run: {e}");
            return ExitCode::from(2);
        }
    };
    let paths = match a.trial.rig.paths() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("lbr-hil run: {e}");
            return ExitCode::from(2);
        }
    };
    let name = run_id(object, motion, a.scene.seed);
    let out = a
        .out
        .unwrap_or_else(|| PathBuf::from("target/hil").join(&name));
    let spec = TrialSpec {
        name,
        object,
        motion,
        speed_mps: a.scene.speed,
        speed_scale: 1.0,
        seed: a.scene.seed,
        timeout_s: a.trial.timeout_s,
        out_dir: out,
        robot_priority: a.trial.rig.robot_priority(),
        quality_window_ms: a.trial.quality_window_ms,
        plant: a.trial.plant,
        clock: a.trial.clock,
        obstacle_post,
        vision,
    };
    let stop = stop_flag();
    let mut progress = |line: &str| println!("{line}");
    match run_trial(&paths, &spec, &stop, &mut progress) {
        Err(e) => {
            eprintln!("lbr-hil run: {e}");
            ExitCode::from(2)
        }
        Ok(r) => {
            if let Some(e) = &r.report_error {
                eprintln!("lbr-hil run: {e}");
            }
            print_result(&r, &spec);
            if r.succeeded() && r.report.is_some() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
    }
}

/// The `RESULT` line: outcome, replans, tracking, reply latency, safety, host and report.
fn print_result(r: &TrialResult, spec: &TrialSpec) {
    let o = &r.record.outcome;
    let lat = crate::rig::report::Stats::of(r.record.cycle_latency_s.iter().copied());
    println!(
        "RESULT grasped={} placed={} time_to_grasp={} replans={} \
         max_tracking_error={:.4}rad reply_latency_p99={} safety_stops={} \
         session_losses={} clock={} sim={:.1}s wall={:.1}s host_steal={} report={}{}",
        yes(o.grasped),
        yes(o.placed),
        o.time_to_grasp_s.map_or("-".into(), |v| format!("{v:.2}s")),
        o.replans,
        r.record.max_tracking_error_rad(),
        lat.map_or("-".into(), |s| format!("{:.0}us", s.p99 * 1e6)),
        r.robot.safety_stops,
        r.session_losses,
        r.clock.name(),
        r.sim_s,
        r.wall_s,
        r.host_steal_ms.map_or("?".into(), |ms| format!("{ms}ms")),
        spec.out_dir.join("report.md").display(),
        o.failure
            .as_deref()
            .map_or(String::new(), |f| format!(" failure=\"{f}\""))
    );
    if let Some(c) = &r.record.contact {
        println!(
            "CONTACT obstacle={} contacts={} min_clearance={:.4}m at={:.2}s",
            c.obstacle, c.contacts, c.min_clearance_m, c.min_at_s
        );
    }
}
