//! The config-errors scenario: the binaries refuse to start on a broken configuration — a missing
//! file, a key with the wrong unit suffix, a value in the wrong type, a negative gain, an
//! unknown key — with a non-zero exit code and a message that names the key (or the file).
//!
//! Each case writes its file into the scenario folder (derived from the shipped one in
//! `config/`, so everything else in it is valid) and runs the real binary with a 10 s limit; a
//! binary that starts anyway is killed and the case fails.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{json, Map, Value};

use crate::rig::children::ChildProc;
use crate::runs::fault_campaign::harness::{not_run, FaultOptions, ScenarioResult};

/// Longest wait for a refusal.
const REFUSAL_TIMEOUT: Duration = Duration::from_secs(10);

/// Which binary a case runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Bin {
    Controller,
    Planner,
    MockRobot,
}

/// One broken configuration.
struct Case {
    name: &'static str,
    bin: Bin,
    /// Edits the shipped table; `None` = no file at all.
    edit: Option<fn(&mut toml::Table)>,
    /// What stderr must mention (case-insensitive).
    names: &'static str,
}

fn table<'a>(t: &'a mut toml::Table, key: &str) -> &'a mut toml::Table {
    let v = t
        .entry(key.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if !v.is_table() {
        *v = toml::Value::Table(toml::Table::new());
    }
    match v {
        toml::Value::Table(t) => t,
        _ => unreachable!("replaced by a table just above"),
    }
}

fn cases() -> Vec<Case> {
    let mut all = controller_cases();
    all.extend(planner_and_robot_cases());
    all
}

/// The controller's broken configurations.
fn controller_cases() -> Vec<Case> {
    vec![
        Case {
            name: "controller_missing_file",
            bin: Bin::Controller,
            edit: None,
            names: "controller.toml",
        },
        Case {
            name: "controller_wrong_unit_key",
            bin: Bin::Controller,
            // stop.timeout_s given in ms under a key that does not exist.
            edit: Some(|t| {
                table(t, "stop").insert("timeout_ms".into(), 5000.into());
            }),
            names: "timeout_ms",
        },
        Case {
            name: "controller_wrong_unit_value",
            bin: Bin::Controller,
            // A unit string where a number in ms is expected.
            edit: Some(|t| {
                table(t, "supervisor").insert("stale_timeout_ms".into(), "20 ms".into());
            }),
            names: "stale_timeout_ms",
        },
        Case {
            name: "controller_negative_gain",
            bin: Bin::Controller,
            edit: Some(|t| {
                table(t, "gains").insert("zeta".into(), (-1.0).into());
            }),
            names: "zeta",
        },
        Case {
            name: "controller_unknown_key",
            bin: Bin::Controller,
            edit: Some(|t| {
                table(t, "gains").insert("omgea".into(), 25.0.into());
            }),
            names: "omgea",
        },
    ]
}

/// The planner's and the mock robot's broken configurations.
fn planner_and_robot_cases() -> Vec<Case> {
    vec![
        Case {
            name: "planner_missing_file",
            bin: Bin::Planner,
            edit: None,
            names: "planner.toml",
        },
        Case {
            name: "planner_wrong_unit_key",
            bin: Bin::Planner,
            edit: Some(|t| {
                table(t, "task").insert("search_timeout_ms".into(), 5000.into());
            }),
            names: "search_timeout_ms",
        },
        Case {
            name: "planner_negative_value",
            bin: Bin::Planner,
            edit: Some(|t| {
                table(t, "task").insert("retarget_position_m".into(), (-0.01).into());
            }),
            names: "retarget_position_m",
        },
        Case {
            name: "planner_unknown_key",
            bin: Bin::Planner,
            edit: Some(|t| {
                t.insert("frobnicate".into(), true.into());
            }),
            names: "frobnicate",
        },
        Case {
            name: "mock_robot_zero_period",
            bin: Bin::MockRobot,
            edit: Some(|t| {
                let m = table(t, "mock_fri");
                table(m, "session").insert("send_period_ms".into(), 0.into());
            }),
            names: "send_period_ms",
        },
        Case {
            name: "mock_robot_unknown_key",
            bin: Bin::MockRobot,
            edit: Some(|t| {
                let m = table(t, "mock_fri");
                table(m, "quality").insert("windw_ms".into(), 100.into());
            }),
            names: "windw_ms",
        },
    ]
}

fn shipped(config_dir: &Path, bin: Bin) -> PathBuf {
    config_dir.join(match bin {
        Bin::Controller => "controller.toml",
        Bin::Planner => "planner.toml",
        Bin::MockRobot => "hil.toml",
    })
}

fn run_case(opts: &FaultOptions, dir: &Path, c: &Case) -> Result<(Option<i32>, String), String> {
    let file_name = shipped(Path::new(""), c.bin);
    let path = match c.edit {
        None => dir.join("missing").join(&file_name),
        Some(edit) => {
            let src = shipped(&opts.paths.config_dir, c.bin);
            let text =
                std::fs::read_to_string(&src).map_err(|e| format!("{}: {e}", src.display()))?;
            let mut t: toml::Table = text
                .parse()
                .map_err(|e| format!("{}: {e}", src.display()))?;
            edit(&mut t);
            let p = dir.join(format!("{}.toml", c.name));
            std::fs::write(&p, t.to_string()).map_err(|e| format!("{}: {e}", p.display()))?;
            p
        }
    };
    let cfg = path.display().to_string();
    let (program, args): (PathBuf, Vec<String>) = match c.bin {
        Bin::Controller => (
            opts.paths
                .binary("lbr-controller")
                .map_err(|e| e.to_string())?,
            [
                "--robot",
                "127.0.0.1:9",
                "--port",
                "0",
                "--bind",
                "127.0.0.1",
                "--rt",
                "off",
                "--no-ipc",
                "--config",
                &cfg,
            ]
            .map(String::from)
            .to_vec(),
        ),
        Bin::Planner => (
            opts.paths
                .binary("lbr-planner")
                .map_err(|e| e.to_string())?,
            ["run", "--config", &cfg, "--prefix", "lbrhil-faults-cfg"]
                .map(String::from)
                .to_vec(),
        ),
        Bin::MockRobot => (
            std::env::current_exe()
                .ok()
                .filter(|p| p.file_name().is_some_and(|n| n == "lbr-hil"))
                .unwrap_or_else(|| opts.paths.bin_dir.join("lbr-hil")),
            [
                "mock-fri",
                "--config",
                &cfg,
                "--listen",
                "127.0.0.1:0",
                "--duration-s",
                "1",
            ]
            .map(String::from)
            .to_vec(),
        ),
    };
    let mut child = ChildProc::spawn(c.name, &program, &args, dir, Duration::from_secs(1))
        .map_err(|e| e.to_string())?;
    let code = child.wait_exit(REFUSAL_TIMEOUT);
    let stderr = std::fs::read_to_string(child.stderr_path()).unwrap_or_default();
    match code {
        None => {
            let _ = child.stop();
            Err(format!(
                "still running after {REFUSAL_TIMEOUT:?} (not refused)"
            ))
        }
        Some(code) => Ok((code, stderr)),
    }
}

/// Runs every case; survived when each exits non-zero within the limit and names its key.
pub fn run(opts: &FaultOptions, progress: &mut dyn FnMut(&str)) -> ScenarioResult {
    let dir = opts.out_dir.join("config-errors");
    let _ = std::fs::remove_dir_all(&dir);
    if let Err(e) = std::fs::create_dir_all(&dir) {
        return not_run("config-errors", format!("{}: {e}", dir.display()));
    }
    let mut problems = Vec::new();
    let mut per_case = Map::new();
    for c in cases() {
        let (ok, entry) = match run_case(opts, &dir, &c) {
            Err(e) => (false, json!({ "error": e })),
            Ok((code, stderr)) => {
                let named = stderr.to_lowercase().contains(&c.names.to_lowercase());
                let refused = code.is_some_and(|c| c != 0);
                let first = stderr
                    .lines()
                    .find(|l| !l.trim().is_empty())
                    .unwrap_or("")
                    .chars()
                    .take(200)
                    .collect::<String>();
                (
                    named && refused,
                    json!({ "exit_code": code, "names_key": named, "message": first }),
                )
            }
        };
        progress(&format!(
            "  config case {}: {} {}",
            c.name,
            if ok { "refused, key named" } else { "FAILED" },
            entry
        ));
        if !ok {
            problems.push(format!("{}: {entry}", c.name));
        }
        per_case.insert(c.name.into(), entry);
    }
    let n = per_case.len();
    let mut figures = Map::new();
    figures.insert("cases".into(), json!(n));
    figures.insert("refused_naming_the_key".into(), json!(n - problems.len()));
    figures.insert("per_case".into(), Value::Object(per_case));
    ScenarioResult {
        name: "config-errors".into(),
        survived: problems.is_empty(),
        detail: if problems.is_empty() {
            format!("all {n} broken configurations refused with a non-zero exit naming the key")
        } else {
            format!("FAILED: {}", problems.join("; "))
        },
        figures,
    }
}
