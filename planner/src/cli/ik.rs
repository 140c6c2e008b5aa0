//! `lbr-planner ik --position x,y,z --quaternion w,x,y,z [--near q1,…,q7] [--psi P] [--json]`:
//! analytic IK of the flange pose (`planner::ik`).
//!
//! Solutions: with `--psi`, every branch (GC) that is feasible at that arm angle; without it,
//! every branch at the middle of its widest joint-limit-feasible ψ interval. With `--near` the
//! first solution is the least-squares nearest one over all branches and arm angles (the seed's
//! rule); the others follow (without `--psi`: at the nearest solution's arm angle).
//! JSON (`--json`, one line): `{"solutions":[{"q":[7],"gc":[3],"psi":…}, …]}` (rad).
//! Unreachable or singular poses, no feasible solution and malformed input: one-line error, exit 2.

use lbrgrasp_planner::ik::{self, Gc, IkSolution};
use lbrgrasp_shared::JointVector;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde_json::json;

use super::{parse_vector, CliError, CliResult};

/// Arguments of `lbr-planner ik`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Flange position in the base frame in m.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    position: String,
    /// Flange orientation as a unit quaternion (w first).
    #[arg(long, value_name = "W,X,Y,Z", allow_hyphen_values = true)]
    quaternion: String,
    /// Seed configuration in rad: list the solution nearest to it first.
    #[arg(long, value_name = "Q1,…,Q7", allow_hyphen_values = true)]
    near: Option<String>,
    /// Arm angle in rad.
    #[arg(long, value_name = "PSI", allow_hyphen_values = true)]
    psi: Option<f64>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Parses the pose; the quaternion must have unit norm to 1e-3 (it is then normalised).
fn pose(args: &Args) -> Result<Isometry3<f64>, CliError> {
    let [x, y, z] = parse_vector::<3>("--position", &args.position)?;
    let [w, qx, qy, qz] = parse_vector::<4>("--quaternion", &args.quaternion)?;
    let q = Quaternion::new(w, qx, qy, qz);
    if (q.norm() - 1.0).abs() > 1e-3 {
        return Err(CliError(format!(
            "--quaternion: norm {} is not 1",
            q.norm()
        )));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// The solutions in output order.
pub fn solutions(
    pose: &Isometry3<f64>,
    near: Option<&JointVector>,
    psi: Option<f64>,
) -> Result<Vec<IkSolution>, CliError> {
    let tcp = Isometry3::identity();
    let mut out = Vec::new();
    if let Some(qn) = near {
        out.push(ik::nearest(pose, &tcp, qn)?);
    }
    let psi_all = psi.or(out.first().map(|s| s.psi));
    match psi_all {
        Some(p) => out.extend(ik::solve_all(pose, &tcp, p)?),
        None => {
            let intervals = ik::feasible_psi_all(pose, &tcp)?;
            for (gc, iv) in Gc::ALL.into_iter().zip(intervals.iter()) {
                let Some(widest) = iv.iter().max_by(|a, b| a.width().total_cmp(&b.width())) else {
                    continue;
                };
                let p = 0.5 * (widest.lo + widest.hi);
                if let Ok(q) = ik::solve(pose, &tcp, gc, p) {
                    out.push(IkSolution { q, gc, psi: p });
                }
            }
        }
    }
    // With --near the nearest may reappear among the branch solutions: list it once.
    if let Some(first) = out.first().copied() {
        let mut rest: Vec<IkSolution> = out
            .into_iter()
            .skip(1)
            .filter(|s| (s.q - first.q).abs().max() > 1e-9)
            .collect();
        rest.insert(0, first);
        out = rest;
    }
    if out.is_empty() {
        return Err(CliError(ik::IkError::NoFeasiblePsi.to_string()));
    }
    Ok(out)
}

/// Runs `lbr-planner ik`.
pub fn run(args: &Args) -> CliResult {
    let pose = pose(args)?;
    let near = args
        .near
        .as_deref()
        .map(|s| parse_vector::<7>("--near", s).map(JointVector::from))
        .transpose()?;
    if let Some(p) = args.psi {
        if !p.is_finite() {
            return Err(CliError("--psi: not a finite number".into()));
        }
    }
    let sols = solutions(&pose, near.as_ref(), args.psi)?;
    if args.json {
        let list: Vec<_> = sols
            .iter()
            .map(|s| json!({"q": s.q.as_slice(), "gc": s.gc.as_array(), "psi": s.psi}))
            .collect();
        println!("{}", json!({ "solutions": list }));
    } else {
        for s in &sols {
            let q: Vec<String> = s.q.iter().map(|v| format!("{v:.6}")).collect();
            println!(
                "gc {:?} psi {:.6} q [{}]",
                s.gc.as_array(),
                s.psi,
                q.join(", ")
            );
        }
    }
    Ok(())
}
