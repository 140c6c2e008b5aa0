//! Steady-state lag of MP-TrajOpt chasing a goal that moves at a constant joint rate, re-targeted
//! whenever it has moved `delta` rad, under ideal tracking — the measurement behind the task's
//! `approach_lead_s` (re-targeted every step the lag is 0.68–0.91 s for 0.08–0.3 rad/s on A1).
//!
//! With MOVING_S > 0 the goal is handed over as moving (`mpc::TargetMotion`, extrapolated
//! MOVING_S ahead) instead of standing still.
//!
//! `cargo run --release -p lbrgrasp-planner --example track_lag -- [RATE_RAD_S] [DELTA_RAD] [LEAD_S] [MOVING_S]`
use lbrgrasp_planner::mpc::{Params, Planner, TargetMotion, MOTION_POINTS};
use lbrgrasp_shared::model::JointVector;

fn main() {
    let args: Vec<f64> = match std::env::args().skip(1).map(|a| a.parse()).collect() {
        Ok(v) => v,
        Err(e) => {
            eprintln!("track_lag: arguments are numbers: RATE_RAD_S DELTA_RAD LEAD_S ({e})");
            std::process::exit(2);
        }
    };
    let rate = *args.first().unwrap_or(&0.155); // rad/s on A1
    let delta = *args.get(1).unwrap_or(&0.022); // rad
    let lead = *args.get(2).unwrap_or(&0.0); // s
                                             // > 0: moving targets (mpc::TargetMotion) extrapolated this long instead of a still goal.
    let moving_s = *args.get(3).unwrap_or(&0.0);
    let mut p = Params::iiwa14();
    p.solver.time_limit_s = 10.0;
    let mut pl = Planner::new(p).unwrap();
    let q0 = JointVector::from_column_slice(&[0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0]);
    pl.reset(&q0, 0).unwrap();
    let goal_at = |t: f64| {
        let mut g = q0;
        g[0] += rate * t;
        g
    };
    let mut last = f64::NEG_INFINITY;
    for k in 0..80 {
        let t = k as f64 * 0.1;
        let g = goal_at(t);
        if (g[0] - last).abs() > delta || k == 0 {
            last = g[0];
            let mut aim = g;
            aim[0] += rate * lead;
            pl.set_targets(None, &aim).unwrap();
            if moving_s > 0.0 {
                let dt = moving_s / (MOTION_POINTS - 1) as f64;
                let table: [JointVector; MOTION_POINTS] =
                    std::array::from_fn(|i| goal_at(t + lead + i as f64 * dt));
                pl.set_target_motion(Some(TargetMotion::same_table((t * 1e9) as u64, dt, table)))
                    .unwrap();
            }
        }
        let r = pl.step().unwrap();
        let x = pl.next_initial_state();
        let tt = t + 0.1;
        if k % 5 == 0 {
            println!(
                "t {:.1} q1 {:.4} qd1 {:.4} goal {:.4} lag {:.3} s  N {} box {}",
                tt,
                x.q[0],
                x.qd[0],
                goal_at(tt)[0],
                (goal_at(tt)[0] - x.q[0]) / rate,
                r.n,
                r.goal_box
            );
        }
    }
}
