//! `lbr-planner plan --from q --goal q [--waypoint q] [--until-goal] [--json]`: one MP-TrajOpt
//! step, or with `--until-goal` the receding-horizon loop run offline under ideal tracking until
//! the goal is reached or `--max-steps` (`planner::mpc`).
//!
//! JSON (`--json`, one line): `{"reached":bool,"duration_s":…,"solve_ms":[per step],"dt":…,
//! "q":[[7]…],"qd":[[7]…],"qdd":[[7]…]}` sampled every `dt` s (≤ 0.01) by exact evaluation of the
//! segments, plus `"steps"` and `"time_optimal_s"`: the synchronised time-optimal rest-to-rest
//! duration from `--from` to `--goal` under the same velocity/acceleration limits and the largest
//! jerk the planned motion uses (`"jerk_max"`, rad/s³), and `"time_optimal_accel_only_s"` (no
//! jerk bound), for comparison. One step: `reached` says whether the plan ends in the goal box.
//! Malformed input and configurations outside the limits: one-line error, exit 2.

use lbrgrasp_planner::mpc::{profile, Params, Planner, Preview};
use lbrgrasp_shared::traj::Segment;
use lbrgrasp_shared::JointVector;
use serde_json::json;

use super::{parse_vector, CliError, CliResult};

/// Arguments of `lbr-planner plan`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Start configuration (at rest) in rad.
    #[arg(long, value_name = "Q1,…,Q7", allow_hyphen_values = true)]
    from: String,
    /// Waypoint passed on the way (not stopped at) in rad.
    #[arg(long, value_name = "Q1,…,Q7", allow_hyphen_values = true)]
    waypoint: Option<String>,
    /// Goal configuration in rad.
    #[arg(long, value_name = "Q1,…,Q7", allow_hyphen_values = true)]
    goal: String,
    /// Run the receding-horizon loop until the goal is reached.
    #[arg(long)]
    until_goal: bool,
    /// Step limit of `--until-goal`.
    #[arg(long, default_value_t = 300)]
    max_steps: usize,
    /// Aggressiveness σ of the cost weights (paper: 20 on the lab robot, 2000 near time-optimal).
    #[arg(long, default_value_t = 20.0)]
    sigma: f64,
    /// Output sampling period in s (0 < dt ≤ 0.01).
    #[arg(long, default_value_t = 0.01)]
    dt: f64,
    /// Print one JSON object instead of a summary.
    #[arg(long)]
    json: bool,
    /// Wall-clock limit per solve in ms, as the daemon has it (default: none, so that the
    /// result depends on the inputs only, not on the host's speed or load; the solver's
    /// iteration cap still holds).
    #[arg(long, value_name = "MS")]
    time_limit_ms: Option<f64>,
}

fn joints(flag: &str, s: &str) -> Result<JointVector, CliError> {
    parse_vector::<7>(flag, s).map(JointVector::from)
}

/// Runs `lbr-planner plan`.
pub fn run(args: &Args) -> CliResult {
    let from = joints("--from", &args.from)?;
    let goal = joints("--goal", &args.goal)?;
    let waypoint = args
        .waypoint
        .as_deref()
        .map(|s| joints("--waypoint", s))
        .transpose()?;
    if !(args.dt > 0.0 && args.dt <= 0.01) {
        return Err(CliError("--dt: must be in (0, 0.01] s".into()));
    }
    let mut params = Params::iiwa14();
    params.sigma = args.sigma;
    match args.time_limit_ms {
        Some(ms) if ms.is_finite() && ms > 0.0 => {
            params.solver.time_limit_s = ms * 1e-3;
        }
        Some(_) => return Err(CliError("--time-limit-ms: must be positive".into())),
        None => {
            params.solver.time_limit_s = f64::INFINITY;
            params.handoff_timeout_s = f64::INFINITY;
        }
    }
    let preview = plan_motion(args, &params, &from, waypoint.as_ref(), &goal)?;
    let t_end_ns = if args.until_goal && !preview.reached {
        preview.segments.last().map_or(0, Segment::end_ns)
    } else {
        (preview.duration_s * 1e9).round() as u64
    };
    let samples = sample(&preview, t_end_ns, (args.dt * 1e9).round() as u64);
    let (t_opt, t_opt_acc) = time_optimal(&params, &from, &goal, samples.jerk_max);
    report(args, &preview, &samples, t_opt, t_opt_acc);
    Ok(())
}

/// One step from rest at `from`, or with `--until-goal` the receding-horizon loop.
fn plan_motion(
    args: &Args,
    params: &Params,
    from: &JointVector,
    waypoint: Option<&JointVector>,
    goal: &JointVector,
) -> Result<Preview, CliError> {
    let mut planner = Planner::new(*params)?;
    planner
        .reset(from, 0)
        .map_err(|e| CliError(format!("--from: {e}")))?;
    let which = if waypoint.is_some() {
        "--waypoint/--goal"
    } else {
        "--goal"
    };
    planner
        .set_targets(waypoint, goal)
        .map_err(|e| CliError(format!("{which}: {e}")))?;
    if args.until_goal {
        return Ok(planner.preview(args.max_steps));
    }
    let r = planner.step();
    let seg = planner.plan().segment;
    let r = r?;
    let end = seg.used().last().copied().unwrap_or_default();
    let in_box = end
        .q
        .iter()
        .zip(goal.iter())
        .all(|(a, b)| (a - b).abs() <= params.epsilon + 1e-6);
    Ok(Preview {
        reached: in_box && r.goal_box,
        duration_s: seg.end_ns() as f64 / 1e9,
        segments: vec![seg],
        steps: vec![Ok(r)],
    })
}

/// The planned motion sampled every `dt_ns` up to `t_end_ns`, and the largest jerk it uses.
struct Samples {
    q: Vec<Vec<f64>>,
    qd: Vec<Vec<f64>>,
    qdd: Vec<Vec<f64>>,
    jerk_max: f64,
}

fn sample(preview: &Preview, t_end_ns: u64, dt_ns: u64) -> Samples {
    let mut s = Samples {
        q: Vec::new(),
        qd: Vec::new(),
        qdd: Vec::new(),
        jerk_max: 0.0,
    };
    let mut t = 0u64;
    loop {
        if let Some(r) = preview.eval(t.min(t_end_ns)) {
            s.q.push(r.q.to_vec());
            s.qd.push(r.qd.to_vec());
            s.qdd.push(r.qdd.to_vec());
            s.jerk_max = r.jerk.iter().fold(s.jerk_max, |m, v| m.max(v.abs()));
        }
        if t >= t_end_ns {
            break;
        }
        t += dt_ns;
    }
    s
}

/// The synchronised time-optimal rest-to-rest durations in s from `from` to `goal` under the
/// planner's scaled limits: with the jerk bounded by `jerk_max`, and with no jerk bound.
fn time_optimal(
    params: &Params,
    from: &JointVector,
    goal: &JointVector,
    jerk_max: f64,
) -> (f64, f64) {
    let v: Vec<f64> = params
        .qd_max
        .iter()
        .map(|v| v * params.limit_scale)
        .collect();
    let a: Vec<f64> = params
        .qdd_max
        .iter()
        .map(|v| v * params.limit_scale)
        .collect();
    let t_opt = profile::synchronised_duration(
        from.as_slice(),
        goal.as_slice(),
        &v,
        &a,
        jerk_max.max(1e-9),
    );
    let t_opt_acc =
        profile::synchronised_duration(from.as_slice(), goal.as_slice(), &v, &a, f64::INFINITY);
    (t_opt, t_opt_acc)
}

/// Prints the JSON line (`--json`) or the one-line summary.
fn report(args: &Args, preview: &Preview, samples: &Samples, t_opt: f64, t_opt_acc: f64) {
    let solve_ms: Vec<f64> = preview
        .steps
        .iter()
        .filter_map(|s| s.as_ref().ok())
        .map(|r| r.solve_time_s * 1e3)
        .collect();
    let failures = preview.steps.iter().filter(|s| s.is_err()).count();
    let jerk_max = samples.jerk_max;
    if args.json {
        println!(
            "{}",
            json!({
                "reached": preview.reached,
                "duration_s": preview.duration_s,
                "steps": preview.steps.len(),
                "failed_steps": failures,
                "solve_ms": solve_ms,
                "dt": args.dt,
                "time_optimal_s": t_opt,
                "time_optimal_accel_only_s": t_opt_acc,
                "jerk_max": jerk_max,
                "q": samples.q,
                "qd": samples.qd,
                "qdd": samples.qdd,
            })
        );
    } else {
        let mut sorted = solve_ms.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN);
        println!(
            "reached {} after {:.2} s in {} steps ({} failed); solve median {:.2} ms; time-optimal (jerk ≤ {:.1} rad/s³) {:.2} s, accel-only {:.2} s",
            preview.reached,
            preview.duration_s,
            preview.steps.len(),
            failures,
            median,
            jerk_max,
            t_opt,
            t_opt_acc
        );
    }
}
