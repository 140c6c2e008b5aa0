//! `lbr-planner ik` end to end: JSON shape, --near gives the seed back, errors exit 2 on one line.

use lbrgrasp_planner::ik;
use lbrgrasp_shared::model::JointVector;

mod cli_support;
use cli_support::run;

fn pose_args(q: &JointVector) -> (String, String) {
    let t = ik::fk(q);
    let p = t.translation.vector;
    let r = t.rotation;
    (
        format!("{},{},{}", p.x, p.y, p.z),
        format!("{},{},{},{}", r.w, r.i, r.j, r.k),
    )
}

#[test]
fn near_returns_the_seed_first_and_every_solution_reaches_the_pose() {
    let qa = JointVector::from([0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2]);
    let (pos, quat) = pose_args(&qa);
    let (code, out, err) = run(&[
        "ik",
        "--position",
        &pos,
        "--quaternion",
        &quat,
        "--near",
        "0.3,-0.5,0.7,1.0,-0.4,0.8,-0.2",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let sols = v["solutions"].as_array().unwrap();
    assert!(sols.len() >= 2);
    let first: Vec<f64> = sols[0]["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        first
            .iter()
            .zip(qa.iter())
            .all(|(a, b)| (a - b).abs() < 1e-8),
        "{first:?}"
    );
    assert_eq!(sols[0]["gc"], serde_json::json!([-1, 1, 1]));
    assert!((sols[0]["psi"].as_f64().unwrap() + 2.7435659153184337).abs() < 1e-8);
    let target = ik::fk(&qa).to_homogeneous();
    for s in sols {
        let q = JointVector::from_iterator(
            s["q"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap()),
        );
        assert!((ik::fk(&q).to_homogeneous() - target).abs().max() < 1e-9);
    }
}

#[test]
fn psi_gives_up_to_eight_branches_and_text_output_works() {
    let qa = JointVector::from([0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2]);
    let (pos, quat) = pose_args(&qa);
    let (code, out, _) = run(&[
        "ik",
        "--position",
        &pos,
        "--quaternion",
        &quat,
        "--psi",
        "-2.7435659153184337",
        "--json",
    ]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let n = v["solutions"].as_array().unwrap().len();
    assert!((1..=8).contains(&n));
    let (code, out, _) = run(&["ik", "--position", &pos, "--quaternion", &quat]);
    assert_eq!(code, 0);
    assert!(out.lines().count() >= 1 && out.contains("gc"));
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    for args in [
        vec!["ik", "--position", "0.5,0.0", "--quaternion", "1,0,0,0"],
        vec!["ik", "--position", "0.5,0.0,NaN", "--quaternion", "1,0,0,0"],
        vec!["ik", "--position", "0.5,0.0,0.5", "--quaternion", "2,0,0,0"],
        vec!["ik", "--position", "3.0,0.0,0.5", "--quaternion", "1,0,0,0"],
        vec![
            "ik",
            "--position",
            "0.5,0.0,0.5",
            "--quaternion",
            "1,0,0,0",
            "--near",
            "1,2,3",
        ],
    ] {
        let (code, out, err) = run(&args);
        assert_eq!(code, 2, "{args:?}: {out} {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(out.is_empty());
    }
}
