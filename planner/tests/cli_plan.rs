//! `lbr-planner plan` end to end: one step and `--until-goal` JSON, sampling, errors.

mod cli_support;
use cli_support::run;

const FROM: &str = "0,0.3,0,-1.2,0,0.8,0";
const WP: &str = "0.5,0.5,0.2,-1.0,0.3,0.9,0.5";
const GOAL: &str = "0.9,0.6,0.3,-0.8,0.5,1.0,1.0";

#[test]
fn until_goal_reaches_and_samples_every_dt() {
    let (code, out, err) = run(&[
        "plan",
        "--from",
        FROM,
        "--waypoint",
        WP,
        "--goal",
        GOAL,
        "--until-goal",
        "--sigma",
        "2000",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["reached"], true);
    let d = v["duration_s"].as_f64().unwrap();
    let q = v["q"].as_array().unwrap();
    assert_eq!(q.len(), (d / 0.01).round() as usize + 1);
    assert_eq!(v["qd"].as_array().unwrap().len(), q.len());
    assert_eq!(v["qdd"].as_array().unwrap().len(), q.len());
    assert_eq!(
        v["solve_ms"].as_array().unwrap().len() + v["failed_steps"].as_u64().unwrap() as usize,
        v["steps"].as_u64().unwrap() as usize
    );
    let last: Vec<f64> = q
        .last()
        .unwrap()
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let goal: Vec<f64> = GOAL.split(',').map(|x| x.parse().unwrap()).collect();
    assert!(
        last.iter().zip(&goal).all(|(a, b)| (a - b).abs() < 1e-3),
        "{last:?}"
    );
    assert!(v["time_optimal_s"].as_f64().unwrap() <= d);
    // Samples are continuous: no jumps larger than v_max · dt.
    for w in q.windows(2) {
        for (a, b) in w[0]
            .as_array()
            .unwrap()
            .iter()
            .zip(w[1].as_array().unwrap())
        {
            assert!((a.as_f64().unwrap() - b.as_f64().unwrap()).abs() <= 2.36 * 0.01 + 1e-9);
        }
    }
}

#[test]
fn one_step_prints_one_plan() {
    let (code, out, err) = run(&[
        "plan", "--from", FROM, "--goal", GOAL, "--json", "--dt", "0.005",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["steps"], 1);
    assert_eq!(v["solve_ms"].as_array().unwrap().len(), 1);
    // N = 20 samples at h = 0.1 s: 1.9 s sampled every 5 ms.
    assert!((v["duration_s"].as_f64().unwrap() - 1.9).abs() < 1e-9);
    assert_eq!(v["q"].as_array().unwrap().len(), 381);
    let (code, out, _) = run(&["plan", "--from", FROM, "--goal", GOAL]);
    assert_eq!(code, 0);
    assert!(out.starts_with("reached"));
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    for args in [
        vec!["plan", "--from", "0,0,0", "--goal", GOAL],
        vec!["plan", "--from", FROM, "--goal", "0,0,0,0,0,0,NaN"],
        vec!["plan", "--from", FROM, "--goal", "0,0,0,0,0,0,3.1"],
        vec![
            "plan",
            "--from",
            FROM,
            "--waypoint",
            "0,2.5,0,0,0,0,0",
            "--goal",
            GOAL,
        ],
        vec!["plan", "--from", FROM, "--goal", GOAL, "--dt", "0.1"],
        vec!["plan", "--goal", GOAL],
    ] {
        let (code, out, err) = run(&args);
        assert_eq!(code, 2, "{args:?}: {out} {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(out.is_empty());
    }
}
