//! `lbr-planner model <fk|jacobian|gravity|mass|rnea|coriolis> --q … [--qd …] [--qdd …]
//! [--urdf PATH] [--json]`: evaluates `lbrgrasp_shared::dynamics` on the robot model: the URDF
//! built into the binary, or the file given with `--urdf`.
//!
//! Output: human-readable text by default; with `--json` exactly one JSON object on one line:
//! `fk` → `{"position":[3],"rotation":[[3],[3],[3]]}` (flange in the base frame, m, row-major),
//! `jacobian` → `{"jacobian":[[7]×6]}` (rows v, ω), `gravity` → `{"gravity":[7]}` (N·m),
//! `mass` → `{"mass":[[7]×7]}` (kg·m²), `rnea` → `{"tau":[7]}` (N·m), `coriolis` →
//! `{"coriolis":[7]}` (N·m, `C(q, q̇) q̇`). Missing `--qd` / `--qdd` are zero.

use std::path::PathBuf;

use clap::ValueEnum;
use lbrgrasp_shared::dynamics;
use lbrgrasp_shared::model;
use lbrgrasp_shared::urdf::{DEFAULT_BASE_LINK, DEFAULT_TIP_LINK};
use lbrgrasp_shared::{JointVector, DOF};
use nalgebra::{Matrix, RawStorage};
use serde_json::{json, Value};

use super::{parse_vector, CliError, CliResult};

/// What to compute.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Query {
    /// Flange pose in the base frame.
    Fk,
    /// Geometric Jacobian at the flange (base frame, rows v then ω).
    Jacobian,
    /// Gravity torques g(q).
    Gravity,
    /// Mass matrix M(q).
    Mass,
    /// Inverse dynamics τ = M q̈ + C q̇ + g.
    Rnea,
    /// Coriolis and centrifugal torques C(q, q̇) q̇.
    Coriolis,
}

/// Arguments of `lbr-planner model`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Quantity to compute.
    #[arg(value_enum)]
    query: Query,
    /// Joint positions in rad, 7 comma-separated numbers.
    #[arg(long, value_name = "Q1,…,Q7", allow_hyphen_values = true)]
    q: String,
    /// Joint velocities in rad/s (default zero).
    #[arg(long, value_name = "QD1,…,QD7", allow_hyphen_values = true)]
    qd: Option<String>,
    /// Joint accelerations in rad/s² (default zero).
    #[arg(long, value_name = "QDD1,…,QDD7", allow_hyphen_values = true)]
    qdd: Option<String>,
    /// Robot description (URDF; relative paths from the current directory).
    #[arg(
        long,
        value_name = "PATH",
        help = format!(
            "Robot description (URDF; relative paths from the current directory). Default: {}",
            model::DEFAULT_URDF_SOURCE
        )
    )]
    urdf: Option<PathBuf>,
    /// Base link of the chain in the URDF.
    #[arg(long, default_value = DEFAULT_BASE_LINK)]
    base_link: String,
    /// Tip link (flange) of the chain in the URDF.
    #[arg(long, default_value = DEFAULT_TIP_LINK)]
    tip_link: String,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

fn joint_vector(flag: &str, text: Option<&str>) -> Result<JointVector, CliError> {
    match text {
        Some(t) => Ok(JointVector::from(parse_vector::<DOF>(flag, t)?)),
        None => Ok(JointVector::zeros()),
    }
}

/// Rows of a matrix as JSON arrays.
fn rows<R: nalgebra::Dim, C: nalgebra::Dim, S: RawStorage<f64, R, C>>(
    m: &Matrix<f64, R, C, S>,
) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

fn text_rows(rows: &[Vec<f64>]) -> String {
    rows.iter()
        .map(|r| r.iter().map(|v| format!("{v:>13.6}")).collect::<String>())
        .collect::<Vec<_>>()
        .join("\n")
}

fn text_vector(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:>13.6}")).collect()
}

/// Runs `lbr-planner model …`.
pub fn run(a: &Args) -> CliResult {
    // Validate the numbers before touching the file so errors name the first problem.
    let q = joint_vector("--q", Some(&a.q))?;
    let qd = joint_vector("--qd", a.qd.as_deref())?;
    let qdd = joint_vector("--qdd", a.qdd.as_deref())?;
    let m = model::load(a.urdf.as_deref(), &a.base_link, &a.tip_link)?;
    let (value, text): (Value, String) = match a.query {
        Query::Fk => {
            let t = dynamics::flange_pose(&m, &q);
            let p: Vec<f64> = t.translation.vector.iter().copied().collect();
            let r = rows(t.rotation.to_rotation_matrix().matrix());
            let text = format!(
                "flange position [m]:\n{}\nflange rotation (rows, base frame):\n{}",
                text_vector(&p),
                text_rows(&r)
            );
            (json!({ "position": p, "rotation": r }), text)
        }
        Query::Jacobian => {
            let j = rows(&dynamics::jacobian(&m, &q));
            let text = format!(
                "flange Jacobian, base frame (rows vx vy vz [m/rad], wx wy wz [1]):\n{}",
                text_rows(&j)
            );
            (json!({ "jacobian": j }), text)
        }
        Query::Gravity => vector_out(
            "gravity",
            "gravity torques g(q) [N·m]",
            &dynamics::gravity(&m, &q),
        ),
        Query::Mass => {
            let mm = rows(&dynamics::mass_matrix(&m, &q));
            let text = format!("mass matrix M(q) [kg·m²]:\n{}", text_rows(&mm));
            (json!({ "mass": mm }), text)
        }
        Query::Rnea => vector_out(
            "tau",
            "joint torques τ = M q̈ + C q̇ + g [N·m]",
            &dynamics::rnea(&m, &q, &qd, &qdd),
        ),
        Query::Coriolis => vector_out(
            "coriolis",
            "Coriolis torques C(q, q̇) q̇ [N·m]",
            &dynamics::coriolis(&m, &q, &qd),
        ),
    };
    if a.json {
        println!("{value}");
    } else {
        println!("{text}");
    }
    Ok(())
}

fn vector_out(key: &str, title: &str, v: &JointVector) -> (Value, String) {
    let v: Vec<f64> = v.iter().copied().collect();
    let text = format!("{title}:\n{}", text_vector(&v));
    (json!({ key: v }), text)
}
