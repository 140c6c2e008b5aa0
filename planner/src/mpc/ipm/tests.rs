//! The banded solver against Clarabel on random one-joint problems.

use super::*;
use crate::mpc::problem::{
    assemble, fill_rhs, joint_values, LimitFormulation, Structure, StructuredSolver,
};
use clarabel::solver::SolverStatus;

/// Deterministic uniform numbers in [0, 1) (LCG, top 53 bits).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

const H: f64 = 0.1;
const GAMMA: f64 = 0.1;

/// A random one-joint problem of horizon `n` in the planner's form (module doc of `problem`).
fn random_joint(rng: &mut Lcg, n: usize) -> JointData {
    let scale = 0.98;
    let v_max = rng.range(0.8, 2.5) * scale;
    let a_max = rng.range(2.0, 10.0) * scale;
    let j_max = rng.range(20.0, 100.0) * scale;
    let half = rng.range(1.5, 3.0);
    let (lo, hi) = (-half + 1e-3, half - 1e-3);
    let q0 = rng.range(lo + 0.3, hi - 0.3);
    let x0 = [
        q0,
        rng.range(-0.4, 0.4) * v_max,
        rng.range(-0.3, 0.3) * a_max,
    ];
    let u0 = rng.range(-0.3, 0.3) * j_max;
    let sigma = 20.0 * 100f64.powf(rng.next());
    let wp = rng.range(lo, hi);
    let goal = rng.range(lo, hi);
    let w1 = sigma / (wp - q0).abs().max(0.01);
    let w2 = sigma / (goal - wp).abs().max(0.01);
    let split = (rng.range(0.0, n as f64) as usize).min(n - 1);
    let mut target = vec![goal; n];
    let mut weight = vec![w2; n];
    for k in 0..=split {
        target[k] = wp;
        weight[k] = w1;
    }
    let inset = |k: usize| FUNNEL * k as f64;
    let mut q_lo: Vec<f64> = (0..n).map(|k| lo + inset(k)).collect();
    let mut q_hi: Vec<f64> = (0..n).map(|k| hi - inset(k)).collect();
    if rng.next() < 0.3 {
        // A tolerance box near the start, where it is reachable.
        let k = (n / 2).max(1);
        let c = q0 + x0[1] * H * k as f64 + rng.range(-0.05, 0.05);
        q_lo[k] = q_lo[k].max(c - 5e-4);
        q_hi[k] = q_hi[k].min(c + 5e-4);
    }
    JointData {
        x0,
        u0,
        q_lo,
        q_hi,
        q_box: (lo, hi),
        v_max,
        a_max,
        j_max,
        target,
        weight,
    }
}

/// Clarabel's solution of `d`: status, objective, rows.
fn clarabel(d: &JointData, settings: &SolverSettings) -> (SolverStatus, f64, Vec<[f64; 4]>) {
    let n = d.target.len();
    let s = Structure {
        n,
        joints: 1,
        contacts: 0,
        limits: LimitFormulation::Bernstein,
    };
    let data = assemble(s, std::slice::from_ref(d), None, H, GAMMA);
    let mut solver = StructuredSolver::new(s, &data, settings).unwrap();
    let (mut q, mut b) = (Vec::new(), Vec::new());
    fill_rhs(s, std::slice::from_ref(d), H, GAMMA, &mut q, &mut b);
    let st = solver.update_rhs_and_solve(&q, &b).unwrap();
    let x = &solver.solver.solution.x;
    (st, solver.solver.solution.obj_val, joint_values(s, x, 0))
}

/// Largest differences of a solution from a reference: objective (relative to max(1, |ref|)),
/// position (rad), every row entry (relative to max(1, |ref|)).
#[derive(Clone, Copy, Debug, Default)]
struct Deviation {
    objective: f64,
    q: f64,
    rows: f64,
}

impl Deviation {
    fn add(&mut self, obj: f64, rows: &[[f64; 4]], ref_obj: f64, ref_rows: &[[f64; 4]]) {
        self.objective = self
            .objective
            .max((obj - ref_obj).abs() / ref_obj.abs().max(1.0));
        for (x, y) in rows.iter().zip(ref_rows) {
            self.q = self.q.max((x[0] - y[0]).abs());
            for (u, v) in x.iter().zip(y) {
                self.rows = self.rows.max((u - v).abs() / v.abs().max(1.0));
            }
        }
    }
}

#[test]
fn matches_clarabel_on_random_problems() {
    let mut rng = Lcg(11);
    let settings = SolverSettings {
        time_limit_s: f64::INFINITY,
        ..SolverSettings::default()
    };
    let tight = SolverSettings {
        tol_gap: 1e-10,
        tol_feas: 1e-10,
        refine_max_iter: 10,
        max_iter: 200,
        ..settings
    };
    let mut solvers: Vec<BandedSolver> = (2..=20).map(BandedSolver::new).collect();
    let (mut banded_dev, mut clarabel_dev, mut banded_vs_default) = (
        Deviation::default(),
        Deviation::default(),
        Deviation::default(),
    );
    let (mut fallbacks, mut both_fail, mut iters, mut solved) = (0, 0, 0u64, 0u64);
    let count = 1000;
    for case in 0..count {
        let n = if rng.next() < 0.7 {
            20
        } else {
            2 + (rng.next() * 18.0) as usize
        };
        let d = random_joint(&mut rng, n);
        let (st, obj, rows) = clarabel(&d, &settings);
        let b = &mut solvers[n - 2];
        assert!(b.load(&d, H, GAMMA));
        let status = b.solve(&settings);
        let ok = st == SolverStatus::Solved;
        if status != BandedStatus::Solved {
            if ok {
                fallbacks += 1;
                println!("case {case}: banded {status:?}, clarabel {st:?} n {n}");
            } else {
                both_fail += 1;
            }
            continue;
        }
        assert!(ok, "case {case}: banded solved, clarabel {st:?}");
        solved += 1;
        iters += u64::from(b.iterations());
        let (tst, tobj, trows) = clarabel(&d, &tight);
        assert_eq!(tst, SolverStatus::Solved, "case {case}: tight reference");
        banded_dev.add(b.objective(), &b.rows(), tobj, &trows);
        clarabel_dev.add(obj, &rows, tobj, &trows);
        banded_vs_default.add(b.objective(), &b.rows(), obj, &rows);
    }
    println!(
        "{count} problems: {solved} solved by both, {fallbacks} fallbacks (banded not solved, \
         Clarabel solved), {both_fail} solved by neither; banded iterations mean {:.1}\n\
         banded vs tight Clarabel {banded_dev:?}\nClarabel (default) vs tight {clarabel_dev:?}\n\
         banded vs Clarabel (default) {banded_vs_default:?}",
        iters as f64 / solved.max(1) as f64
    );
    assert!(banded_dev.objective < 1e-6 && banded_vs_default.objective < 1e-6);
    assert!(fallbacks <= 30);
}

#[test]
#[ignore]
fn profile_banded() {
    let mut rng = Lcg(11);
    let settings = SolverSettings::default();
    let problems: Vec<JointData> = (0..200).map(|_| random_joint(&mut rng, 20)).collect();
    let mut b = BandedSolver::new(20);
    let cpu = || {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: valid timespec, constant clock id.
        unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    };
    let t = cpu();
    let mut iters = 0u64;
    for _ in 0..20 {
        for d in &problems {
            assert!(b.load(d, H, GAMMA));
            let _ = b.solve(&settings);
            iters += u64::from(b.iterations());
        }
    }
    let e = cpu() - t;
    println!(
        "{:.1} us per solve, {:.2} us per iteration",
        e / 4000.0 * 1e6,
        e / iters as f64 * 1e6
    );
}
