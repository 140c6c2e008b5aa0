//! Report: files written atomically, valid PNGs, CSV header and rows, markdown table, campaign
//! JSON in its exact shape.

use std::path::{Path, PathBuf};

use lbrgrasp_hil::rig::report::{
    csv_header, report_markdown, trace_csv, write_atomic, write_campaign, write_report,
    CampaignSummary, RunEvent, RunOutcome, RunRecord, Sample, Stats, TopViewOutline, TrialSummary,
    PLOT_FILES,
};
use lbrgrasp_hil::world::scene::SceneConfig;

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];

fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("report-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A plausible 8 s run at 1 kHz: the object on a conveyor, the TCP catching up with it.
fn synthetic_run() -> RunRecord {
    let n = 8000;
    let samples = (0..n)
        .map(|k| {
            let t = k as f64 * 0.001;
            let mut q = [0.0; 7];
            let mut qd = [0.0; 7];
            for j in 0..7 {
                let jf = j as f64;
                qd[j] = 0.3 * (0.5 * t + jf).sin() + 0.1 * jf;
                q[j] = qd[j] + 0.002 * (7.0 * t + jf).sin() * (-0.3 * t).exp();
            }
            let obj = [0.6, -0.2 + 0.07 * t, 0.015];
            let s = (t / 5.0).min(1.0);
            let tcp = [
                0.5 + s * (obj[0] - 0.5),
                0.0 + s * (obj[1] - 0.0),
                0.5 + s * (obj[2] + 0.1 - 0.5),
            ];
            Sample {
                t_s: t,
                q_rad: q,
                q_d_rad: qd,
                tcp_m: tcp,
                object_m: Some(obj),
                fri_quality: if k % 997 == 0 { 2 } else { 3 },
            }
        })
        .collect();
    RunRecord {
        name: "orange-drill-linear-s7".into(),
        object: "orange drill".into(),
        motion: "linear".into(),
        seed: 7,
        samples,
        solve_times_s: (0..80)
            .map(|k| 0.002 + 0.0005 * ((k * 37 % 11) as f64))
            .collect(),
        cycle_latency_s: (0..8000)
            .map(|k| 3e-6 + 1e-7 * ((k * 13 % 29) as f64))
            .collect(),
        events: vec![
            RunEvent {
                t_s: 0.4,
                kind: "detected".into(),
                detail: "first pose".into(),
            },
            RunEvent {
                t_s: 5.1,
                kind: "grasped".into(),
                detail: "position error 3 mm".into(),
            },
        ],
        outcome: RunOutcome {
            grasped: true,
            placed: true,
            time_to_grasp_s: Some(5.1),
            replans: 48,
            grasp_attempts: 1,
            failure: None,
        },
        outline: Some(TopViewOutline::from(&SceneConfig::default())),
        contact: None,
    }
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_default();
    assert!(
        bytes.len() > 10_000,
        "{} is only {} bytes",
        path.display(),
        bytes.len()
    );
    assert_eq!(
        bytes.get(..8),
        Some(&PNG_SIGNATURE[..]),
        "{}",
        path.display()
    );
    // IHDR follows the signature; width and height are big-endian u32.
    assert_eq!(bytes.get(12..16), Some(&b"IHDR"[..]));
    let be = |r: std::ops::Range<usize>| {
        bytes
            .get(r)
            .map_or(0, |b| u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    };
    assert!(be(16..20) >= 800 && be(20..24) >= 600, "{}", path.display());
}

#[test]
fn writes_a_complete_report_folder() {
    let dir = out_dir("complete");
    let rec = synthetic_run();
    let files = write_report(&rec, &dir).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(files.plots.len(), PLOT_FILES.len());
    for p in &files.plots {
        assert_png(p);
    }
    let csv = std::fs::read_to_string(&files.trace_csv).unwrap_or_default();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(csv_header().as_str()));
    let header_cols = csv_header().split(',').count();
    assert_eq!(header_cols, 1 + 7 + 7 + 1 + 3 + 3 + 1);
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), rec.samples.len());
    for r in rows.iter().step_by(500) {
        let cols: Vec<f64> = r
            .split(',')
            .map(|c| c.parse().unwrap_or(f64::NAN))
            .collect();
        assert_eq!(cols.len(), header_cols);
        assert!(cols.iter().all(|c| c.is_finite()), "{r}");
        // Tracking error column is max |q - q_d|.
        let e = (0..7)
            .map(|j| (cols[1 + j] - cols[8 + j]).abs())
            .fold(0.0, f64::max);
        assert!((cols[15] - e).abs() < 2e-6);
    }
    let md = std::fs::read_to_string(&files.report_md).unwrap_or_default();
    for needle in [
        "| Success rate | 1.00 |",
        "| Closed-loop replanning | yes (48 replans) |",
        "| Time to grasp | 5.10 s |",
        "Solve time median / p99 / max",
        "Controller cycle latency median / p99 / max",
        "| FRI quality | lowest GOOD, EXCELLENT in",
        "![Joint positions",
        "(path_top.png)",
        "`grasped` position error 3 mm",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle:?}:\n{md}");
    }
    // No temporary file is left behind.
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .map(|d| d.filter_map(Result::ok).map(|e| e.file_name()).collect())
        .unwrap_or_default();
    assert!(
        leftovers
            .iter()
            .all(|n| !n.to_string_lossy().starts_with('.')),
        "{leftovers:?}"
    );
    assert_eq!(leftovers.len(), PLOT_FILES.len() + 2, "{leftovers:?}");
}

#[test]
fn empty_and_odd_records_still_give_a_report() {
    let dir = out_dir("empty");
    let mut rec = RunRecord {
        name: "empty".into(),
        ..RunRecord::default()
    };
    rec.outcome.failure = Some("vision: object not detected".into());
    let files = write_report(&rec, &dir).unwrap_or_else(|e| panic!("{e}"));
    for p in &files.plots {
        let bytes = std::fs::read(p).unwrap_or_default();
        assert_eq!(bytes.get(..8), Some(&PNG_SIGNATURE[..]));
    }
    let md = std::fs::read_to_string(&files.report_md).unwrap_or_default();
    assert!(
        md.contains("**failed**: vision: object not detected"),
        "{md}"
    );
    assert!(md.contains("| Success rate | 0.00 |"));
    // NaN samples are skipped in plots, written as NaN in the CSV.
    let mut rec = synthetic_run();
    rec.samples.truncate(100);
    rec.samples[10].q_rad[3] = f64::NAN;
    rec.samples[11].object_m = None;
    rec.solve_times_s.push(f64::INFINITY);
    let csv = trace_csv(&rec);
    assert!(report_markdown(&rec).contains("| Success rate | 1.00 |"));
    assert!(csv.lines().nth(11).is_some_and(|l| l.contains("NaN")));
    assert!(csv.lines().nth(12).is_some_and(|l| l.contains(",,,")));
}

#[test]
fn atomic_write_replaces_whole_files_and_cleans_up_on_error() {
    let dir = out_dir("atomic");
    std::fs::create_dir_all(&dir).unwrap_or_default();
    let p = dir.join("x.json");
    write_atomic(&p, b"first").unwrap_or_else(|e| panic!("{e}"));
    write_atomic(&p, b"second, longer").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(std::fs::read(&p).unwrap_or_default(), b"second, longer");
    let bad = dir.join("missing-folder").join("y.json");
    assert!(write_atomic(&bad, b"z").is_err());
    let names: Vec<_> = std::fs::read_dir(&dir)
        .map(|d| d.filter_map(Result::ok).map(|e| e.file_name()).collect())
        .unwrap_or_default();
    assert_eq!(names.len(), 1, "{names:?}");
}

#[test]
fn campaign_json_has_its_shape() {
    let ok = synthetic_run().trial_summary();
    let failed = TrialSummary {
        object: "scale".into(),
        motion: "random_walk".into(),
        grasped: false,
        placed: false,
        time_to_grasp_s: None,
        replans: 3,
        grasp_attempts: 2,
        max_tracking_error_rad: 0.0125,
        failure: Some("grasp missed: relative speed 0.09 m/s".into()),
        host_steal_ms: Some(30),
        max_external_torque_nm: None,
        clock: None,
        plant: None,
        tracking_max_rad: None,
        tracking_rms_rad: None,
        sim_s: None,
        wall_s: None,
        lockstep_stalls: None,
        contacts: None,
        min_clearance_m: None,
    };
    let c = CampaignSummary::from_trials(vec![ok.clone(), failed.clone(), ok.clone(), ok]);
    assert_eq!(c.success_rate, 0.75);
    let json = c.to_json();
    let expected_first = format!(
        "{{\"trials\":[{{\"object\":\"orange drill\",\"motion\":\"linear\",\"grasped\":true,\
         \"placed\":true,\"time_to_grasp_s\":5.1,\"replans\":48,\"grasp_attempts\":1,\
         \"max_tracking_error_rad\":{},\
         \"failure\":null,\"tracking_max_rad\":[",
        synthetic_run().max_tracking_error_rad()
    );
    assert!(json.starts_with(&expected_first), "{json}");
    assert!(json.contains(
        "{\"object\":\"scale\",\"motion\":\"random_walk\",\"grasped\":false,\"placed\":false,\
         \"time_to_grasp_s\":null,\"replans\":3,\"grasp_attempts\":2,\"max_tracking_error_rad\":0.0125,\
         \"failure\":\"grasp missed: relative speed 0.09 m/s\",\"host_steal_ms\":30}"
    ));
    assert!(json.ends_with("],\"success_rate\":0.75}"), "{json}");
    let back: CampaignSummary = serde_json::from_str(&json).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(back, c);
    assert!(
        serde_json::from_str::<CampaignSummary>(r#"{"trials":[],"success_rate":1,"x":2}"#).is_err()
    );
    assert_eq!(c.moving_replanned(), (4, 4));
    assert_eq!(
        c.failure_counts(),
        vec![("grasp missed: relative speed 0.09 m/s".to_string(), 1)]
    );
    let md = c.markdown();
    assert!(
        md.contains("| Seed framework (hardware, moving) | 0.92 | yes |"),
        "{md}"
    );
    assert!(
        md.contains("| lbrgrasp (HIL, 4 trials, 3 ok) | 0.75 | yes (4/4 moving trials) |"),
        "{md}"
    );
    assert!(md.contains("- 1 × grasp missed"), "{md}");
    let dir = out_dir("campaign");
    write_campaign(&c, &dir).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        std::fs::read_to_string(dir.join("campaign.json")).unwrap_or_default(),
        json
    );
    assert_eq!(CampaignSummary::from_trials(Vec::new()).success_rate, 0.0);
}

#[test]
fn stats_use_nearest_rank_percentiles() {
    let s = Stats::of((1..=100).map(f64::from)).unwrap_or_else(|| panic!("stats"));
    assert_eq!((s.n, s.median, s.p99, s.max), (100, 50.0, 99.0, 100.0));
    assert_eq!(s.mean, 50.5);
    assert_eq!(Stats::of([f64::NAN]), None);
    let one = Stats::of([2.0, f64::INFINITY]).unwrap_or_else(|| panic!("stats"));
    assert_eq!((one.n, one.median, one.p99, one.max), (1, 2.0, 2.0, 2.0));
}
