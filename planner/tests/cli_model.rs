//! `lbr-planner model …` as a user runs it: real binary, real `models/iiwa14.urdf` (found from
//! the repository root as the working directory, like `make demo`).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

const Q_A: &str = "0.3,-0.5,0.7,1.0,-0.4,0.8,-0.2";

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn run_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lbr-planner"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run lbr-planner")
}

fn run(args: &[&str]) -> Output {
    run_in(&repo_root(), args)
}

/// Runs with `--json`, checks success and exactly one JSON object on stdout.
fn json(args: &[&str]) -> Value {
    let mut all = args.to_vec();
    all.push("--json");
    let out = run(&all);
    assert!(
        out.status.success(),
        "{:?}: {}",
        args,
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.trim_end().lines().count(), 1, "one line: {text}");
    let v: Value = serde_json::from_str(&text).unwrap();
    assert!(v.is_object());
    v
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn matrix(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(numbers).collect()
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

/// Runs, expects exit code 2 and one line on stderr; returns that line.
fn fails(dir: &Path, args: &[&str]) -> String {
    let out = run_in(dir, args);
    assert_eq!(out.status.code(), Some(2), "{args:?}");
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err:?}");
    assert!(out.stdout.is_empty());
    err
}

#[test]
fn fk_json_is_the_golden_pose() {
    let v = json(&["model", "fk", "--q", Q_A]);
    assert_eq!(v.as_object().unwrap().len(), 2);
    assert!(close(
        &numbers(&v["position"]),
        &[-0.482971, -0.424034, 0.898208],
        1e-6
    ));
    let r = matrix(&v["rotation"]);
    assert!(
        close(&r[0], &[0.706401, -0.633155, -0.316404], 1e-6),
        "row-major"
    );
    assert!(close(&r[2], &[0.538785, 0.191097, 0.820483], 1e-6));
}

#[test]
fn every_query_has_its_json_shape() {
    let j = matrix(&json(&["model", "jacobian", "--q", Q_A])["jacobian"]);
    assert_eq!((j.len(), j[0].len()), (6, 7));
    let g = numbers(&json(&["model", "gravity", "--q", Q_A])["gravity"]);
    assert!(
        close(&g, &[0.0, 39.583, 5.071, -17.621, 0.465, 0.222, 0.0], 1e-3),
        "{g:?}"
    );
    let m = matrix(&json(&["model", "mass", "--q", Q_A])["mass"]);
    assert_eq!((m.len(), m[6].len()), (7, 7));
    assert!((m[0][0] - 1.785032142652538).abs() < 1e-9);
    let v = "0.1,-0.2,0.3,-0.4,0.5,-0.6,0.7";
    let a = "0.5,-0.4,0.3,-0.2,0.1,0.0,-0.1";
    let tau = numbers(&json(&["model", "rnea", "--q", Q_A, "--qd", v, "--qdd", a])["tau"]);
    assert!((tau[1] - 38.80126027299938).abs() < 1e-9);
    let c = numbers(&json(&["model", "coriolis", "--q", Q_A, "--qd", v])["coriolis"]);
    // nle − g from the Pinocchio reference values.
    assert!((c[0] - (-0.17313822097348852 - 4.583000645652646e-15)).abs() < 1e-9);
}

#[test]
fn help_is_not_an_error() {
    let out = run(&["--help"]);
    assert!(out.status.success());
    assert!(String::from_utf8(out.stdout).unwrap().contains("model"));
    let out = run(&["model", "--help"]);
    assert!(out.status.success());
    assert!(String::from_utf8(out.stdout).unwrap().contains("--urdf"));
}

#[test]
fn human_output_by_default() {
    let out = run(&["model", "fk", "--q", Q_A]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("flange position [m]"), "{text}");
    assert!(text.contains("-0.482971"));
    assert!(serde_json::from_str::<Value>(&text).is_err());
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    let root = repo_root();
    assert!(fails(&root, &["model", "fk", "--q", "0,0,0,0,0,0"]).contains("expected 7"));
    assert!(fails(&root, &["model", "fk", "--q", "0,0,0,0,0,0,0,0"]).contains("got 8"));
    assert!(fails(&root, &["model", "gravity", "--q", "0,0,0,NaN,0,0,0"]).contains("finite"));
    assert!(fails(&root, &["model", "rnea", "--q", Q_A, "--qd", "1,2"]).contains("--qd"));
    assert!(fails(
        &root,
        &["model", "fk", "--q", Q_A, "--urdf", "no/such.urdf"]
    )
    .contains("no/such.urdf"));
    assert!(fails(&root, &["model", "fk"]).contains("--q"));
    assert!(fails(&root, &["model", "inertia", "--q", Q_A]).contains("inertia"));
}

#[test]
fn default_urdf_is_built_in_and_works_from_any_directory() {
    // Outside the repository there is no models/iiwa14.urdf: the built-in copy answers, and
    // exactly as the repository's file does.
    let dir = std::env::temp_dir();
    let urdf = repo_root().join("models/iiwa14.urdf");
    let built_in = run_in(&dir, &["model", "fk", "--q", Q_A, "--json"]);
    assert!(
        built_in.status.success(),
        "{}",
        String::from_utf8_lossy(&built_in.stderr)
    );
    // An explicit absolute path works from anywhere (and wins over the built-in copy).
    let out = run_in(
        &dir,
        &[
            "model",
            "fk",
            "--q",
            Q_A,
            "--urdf",
            urdf.to_str().unwrap(),
            "--json",
        ],
    );
    assert!(out.status.success());
    assert_eq!(built_in.stdout, out.stdout);
}

#[test]
fn a_urdf_that_is_not_a_robot_is_reported() {
    let dir = std::env::temp_dir().join(format!("lbr-cli-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.urdf");
    std::fs::write(
        &bad,
        "<robot name=\"x\"><link name=\"lbr_link_0\"/></robot>",
    )
    .unwrap();
    let err = fails(
        &dir,
        &["model", "fk", "--q", Q_A, "--urdf", bad.to_str().unwrap()],
    );
    assert!(err.contains("lbr_link_ee"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
