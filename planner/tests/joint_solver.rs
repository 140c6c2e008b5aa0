//! The banded per-joint solver against Clarabel in whole planning runs, and the plans'
//! independence of the thread count.

mod rng_support;
use rng_support::Lcg;

use lbrgrasp_planner::mpc::{JointSolver, MpcError, Params, Planner, PlannerState, StepReport};
use lbrgrasp_shared::model::{JointVector, DOF};
use lbrgrasp_shared::traj::Sample;

/// Deterministic parameters: no wall-clock limits.
fn params(solver: JointSolver, threads: usize, sigma: f64) -> Params {
    let mut p = Params::iiwa14();
    p.joint_solver = solver;
    p.threads = threads;
    p.sigma = sigma;
    p.solver.time_limit_s = f64::INFINITY;
    p.handoff_timeout_s = f64::INFINITY;
    p
}

/// A motion: from, waypoint, goal (rad).
type Case = (JointVector, Option<JointVector>, JointVector);

/// The benches' motion and `extra` random ones (every other with a waypoint).
fn cases(extra: usize) -> Vec<Case> {
    let p = Params::iiwa14();
    let mut cases = vec![(
        JointVector::from([0.0, 0.3, 0.0, -1.2, 0.0, 0.8, 0.0]),
        Some(JointVector::from([0.5, 0.5, 0.2, -1.0, 0.3, 0.9, 0.5])),
        JointVector::from([0.9, 0.6, 0.3, -0.8, 0.5, 1.0, 1.0]),
    )];
    let mut rng = Lcg(5);
    for i in 0..extra {
        let mut cfg = || {
            JointVector::from_iterator(
                (0..DOF).map(|j| rng.range(p.q_lower[j] + 0.3, p.q_upper[j] - 0.3)),
            )
        };
        let (a, b, c) = (cfg(), cfg(), cfg());
        cases.push((a, (i % 2 == 0).then_some(b), c));
    }
    cases
}

/// Steps per motion (or until the goal): the start, the waypoint and, for short motions, the
/// arrival, with the tolerance boxes and the shrinking horizon.
const STEPS: usize = 60;

/// Every step of the motion: the state before it, its report and the plan it made.
type Step = (PlannerState, StepReport, Vec<Sample>);

fn run(p: Params, (from, wp, goal): &Case) -> Vec<Step> {
    let mut planner = Planner::new(p).unwrap();
    planner.reset(from, 0).unwrap();
    planner.set_targets(wp.as_ref(), goal).unwrap();
    let mut out = Vec::new();
    for _ in 0..STEPS {
        let s = planner.state();
        let r = planner.step().unwrap();
        out.push((s, r, planner.plan().samples().to_vec()));
        if r.at_goal {
            break;
        }
    }
    out
}

/// Largest position difference (rad) of two plans, infinite if their lengths differ.
fn plan_difference(a: &[Sample], b: &[Sample]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.q.iter().zip(&y.q).map(|(u, v)| (u - v).abs()))
        .fold(0.0, f64::max)
}

/// Clarabel's settings tightened to a reference (gap and feasibility 1e-10, refinement on).
fn tight(sigma: f64) -> Params {
    let mut p = params(JointSolver::Clarabel, 1, sigma);
    p.solver.tol_gap = 1e-10;
    p.solver.tol_feas = 1e-10;
    p.solver.refine_max_iter = 10;
    p.solver.max_iter = 200;
    p
}

/// Largest plan difference (rad) and relative cost difference seen.
#[derive(Default, Debug)]
struct Worst {
    q: f64,
    cost: f64,
}

impl Worst {
    fn add(&mut self, a: (&[Sample], f64), b: (&[Sample], f64)) {
        self.q = self.q.max(plan_difference(a.0, b.0));
        self.cost = self.cost.max((a.1 - b.1).abs() / b.1.abs().max(1.0));
    }
}

/// Every step of Clarabel's runs (seven motions, σ 20…2000) replayed from the same state with
/// the banded solver and with a tight Clarabel reference (replaying keeps rounding-size
/// differences from changing later decisions). At the default tolerances both solvers are
/// within their accuracy of the reference; the banded solver is the closer one here (plans
/// within 1e-3 rad of the reference, Clarabel's within 5e-3 rad on the hardest steps, a
/// waypoint box one sample ahead at σ = 2000).
#[test]
fn banded_and_clarabel_make_the_same_plans() {
    let (mut banded_ref, mut clarabel_ref, mut banded_clarabel) =
        (Worst::default(), Worst::default(), Worst::default());
    let (mut steps, mut fallbacks) = (0, 0);
    for (i, case) in cases(6).iter().enumerate() {
        let sigma = [20.0, 200.0, 2000.0][i % 3];
        let reference = run(params(JointSolver::Clarabel, 1, sigma), case);
        // A whole run with the banded solver (its own decisions) completes too.
        let own = run(params(JointSolver::Banded, 1, sigma), case);
        fallbacks += own.iter().map(|s| s.1.fallbacks).sum::<u32>();
        let mut banded = Planner::new(params(JointSolver::Banded, 1, sigma)).unwrap();
        let mut tight = Planner::new(tight(sigma)).unwrap();
        for (state, rep, plan) in &reference {
            banded.set_state(state);
            let r = banded.step().unwrap();
            tight.set_state(state);
            let t = tight.step().unwrap();
            let key = |r: &StepReport| (r.n, r.waypoint_index, r.goal_box);
            assert_eq!(key(&r), key(rep));
            let (b, c, t) = (
                (banded.plan().samples(), r.cost),
                (plan.as_slice(), rep.cost),
                (tight.plan().samples(), t.cost),
            );
            banded_ref.add(b, t);
            clarabel_ref.add(c, t);
            banded_clarabel.add(b, c);
            fallbacks += r.fallbacks;
            steps += 1;
        }
    }
    println!(
        "{steps} replayed steps, {fallbacks} joints left to Clarabel; banded vs reference \
         {banded_ref:?}, Clarabel vs reference {clarabel_ref:?}, banded vs Clarabel \
         {banded_clarabel:?}"
    );
    assert!(
        banded_ref.q < 1e-3 && banded_ref.cost < 1e-4,
        "{banded_ref:?}"
    );
    assert!(
        banded_clarabel.q < 1e-2 && banded_clarabel.cost < 1e-3,
        "{banded_clarabel:?}"
    );
    assert!(fallbacks <= 20, "{fallbacks} fallbacks");
}

#[test]
fn plans_do_not_depend_on_the_thread_count() {
    for case in cases(2) {
        let one = run(params(JointSolver::Banded, 1, 20.0), &case);
        for threads in [2, 4] {
            let other = run(params(JointSolver::Banded, threads, 20.0), &case);
            assert_eq!(one.len(), other.len());
            for (a, b) in one.iter().zip(&other) {
                assert_eq!(a.2, b.2, "threads = {threads}");
            }
        }
    }
}

#[test]
fn thread_count_is_validated() {
    for threads in [0, DOF + 1] {
        let p = params(JointSolver::Banded, threads, 20.0);
        assert!(matches!(Planner::new(p), Err(MpcError::Params(_))));
    }
    assert!(Planner::new(params(JointSolver::Banded, DOF, 20.0)).is_ok());
}

#[test]
fn the_daemon_config_selects_the_joint_solver() {
    use lbrgrasp_planner::daemon::{ConfigError, PlannerConfig, EMBEDDED_TOML};
    // The shipped file names the solver; each case replaces that line.
    let with = |line: &str| {
        EMBEDDED_TOML
            .lines()
            .filter(|l| !l.trim_start().starts_with("joint_solver"))
            .collect::<Vec<_>>()
            .join("\n")
            .replacen("[mpc]", &format!("[mpc]\n{line}"), 1)
    };
    assert!(EMBEDDED_TOML.contains("joint_solver = \"banded\""));
    let default = PlannerConfig::from_toml(EMBEDDED_TOML).unwrap();
    assert_eq!(default.mpc_params().joint_solver, JointSolver::Banded);
    let c = PlannerConfig::from_toml(&with("joint_solver = \"clarabel\"")).unwrap();
    assert_eq!(c.mpc_params().joint_solver, JointSolver::Clarabel);
    let b = PlannerConfig::from_toml(&with("joint_solver = \"banded\"")).unwrap();
    assert_eq!(b.mpc_params().joint_solver, JointSolver::Banded);
    assert!(matches!(
        PlannerConfig::from_toml(&with("joint_solver = \"osqp\"")),
        Err(ConfigError::Parse(_))
    ));
}
