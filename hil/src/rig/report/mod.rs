//! Run reports and campaign summaries.
//!
//! A run folder with `report.md` (the seed's Table II columns —
//! success rate, closed-loop replanning — plus time to grasp, tracking error, solve times,
//! controller cycle latency and FRI quality), `trace.csv` of the robot-side signals and five PNG
//! plots drawn with plotters and an embedded font (Noto Sans from the `ttf-noto-sans` crate, so
//! no system fontconfig is needed; DESIGN.md, docs/realtime-and-ipc.md §6). The campaign JSON is
//! `{"trials":[…],"success_rate":…}` ([`CampaignSummary`]).
//!
//! # Guarantees
//! * Every file is written to a temporary file in the same folder, flushed to disk and renamed
//!   into place, so a reader never sees a half-written file; `report.md` is written last, so its
//!   presence means the whole folder is complete.
//! * Nothing here panics on odd data: empty series give empty plots with a "no data" note,
//!   non-finite values are skipped in plots and written as `NaN` in the CSV.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::chart::MeshStyle;
use plotters::coord::cartesian::Cartesian2d;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;
use serde::{Deserialize, Serialize};

/// Number of joints of the iiwa.
pub const JOINTS: usize = 7;

/// Errors while writing a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// File system.
    #[error("report: {path}: {source}")]
    Io {
        /// The file or folder.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// Drawing a plot failed.
    #[error("report: plot {file}: {message}")]
    Plot {
        /// The PNG being drawn.
        file: String,
        /// The plotters error.
        message: String,
    },
    /// The embedded font could not be registered.
    #[error("report: embedded font rejected")]
    Font,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// One robot-side sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Time in s since the start of the run (scene time).
    pub t_s: f64,
    /// Measured joint positions in rad.
    pub q_rad: [f64; JOINTS],
    /// Reference joint positions in rad.
    pub q_d_rad: [f64; JOINTS],
    /// TCP position in m, base frame.
    pub tcp_m: [f64; 3],
    /// True object position in m, base frame (absent before the object exists).
    pub object_m: Option<[f64; 3]>,
    /// FRI connection quality: 0 POOR, 1 FAIR, 2 GOOD, 3 EXCELLENT (`FRIConnectionQuality`).
    pub fri_quality: u8,
}

impl Sample {
    /// Tracking error in rad: the largest `|q_i − q_d,i|` over the joints.
    pub fn tracking_error_rad(&self) -> f64 {
        self.q_rad
            .iter()
            .zip(self.q_d_rad.iter())
            .map(|(q, d)| (q - d).abs())
            .fold(0.0, f64::max)
    }
}

/// Something that happened during a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunEvent {
    /// Time in s since the start of the run.
    pub t_s: f64,
    /// Short kind, e.g. `grasped`, `replan`, `safety_stop`.
    pub kind: String,
    /// Free text.
    pub detail: String,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RunOutcome {
    /// The object was grasped.
    pub grasped: bool,
    /// The object was placed within tolerance.
    pub placed: bool,
    /// Time in s from the command to the grasp.
    pub time_to_grasp_s: Option<f64>,
    /// Number of replanning steps that changed the goal (closed-loop replanning).
    pub replans: u32,
    /// Gripper close commands (a miss the gripper reports is followed by another attempt).
    #[serde(default)]
    pub grasp_attempts: u32,
    /// Why the run failed, if it did.
    pub failure: Option<String>,
}

/// Everything recorded during one run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RunRecord {
    /// Run name (folder name).
    pub name: String,
    /// Object phrase.
    pub object: String,
    /// Motion name ([`crate::world::scene::MotionKind::name`]).
    pub motion: String,
    /// Seed of the run.
    pub seed: u64,
    /// Robot-side time series.
    pub samples: Vec<Sample>,
    /// MP-TrajOpt solve times in s.
    pub solve_times_s: Vec<f64>,
    /// Controller cycle latencies in s (FRI receive to send).
    pub cycle_latency_s: Vec<f64>,
    /// Events in time order.
    pub events: Vec<RunEvent>,
    /// Result.
    pub outcome: RunOutcome,
    /// Place box and workspace for the top-view plot, if known.
    pub outline: Option<TopViewOutline>,
    /// Contact with an obstacle of the cell (a trial with a post), if it had one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact: Option<ContactRecord>,
}

/// Contact of the robot's collision bodies and the held object with an obstacle of the cell,
/// measured on the simulated arm every world-loop pass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactRecord {
    /// Which obstacle ("post").
    pub obstacle: String,
    /// Separate contacts (distance below 0).
    pub contacts: u32,
    /// Smallest signed distance over the trial, m.
    pub min_clearance_m: f64,
    /// Scene time of the smallest distance, s.
    pub min_at_s: f64,
}

/// Rectangles drawn in the top view, in m of the base frame, each `[x_min, x_max, y_min, y_max]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TopViewOutline {
    /// The place box's inner extent.
    pub place_box_m: [f64; 4],
    /// The workspace the grasp points stay in.
    pub workspace_m: [f64; 4],
}

impl From<&crate::world::scene::SceneConfig> for TopViewOutline {
    fn from(c: &crate::world::scene::SceneConfig) -> Self {
        let [px, py, _] = c.place.center_m;
        let [hx, hy] = c.place.half_extent_m;
        Self {
            place_box_m: [px - hx, px + hx, py - hy, py + hy],
            workspace_m: [
                c.workspace.x_m[0],
                c.workspace.x_m[1],
                c.workspace.y_m[0],
                c.workspace.y_m[1],
            ],
        }
    }
}

/// Order statistics of a series (nearest-rank percentiles; non-finite values ignored).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Number of finite values.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

impl Stats {
    /// Statistics of `values`; `None` when there is no finite value.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Stats> {
        let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let rank = |p: f64| {
            let k = ((p * n as f64).ceil() as usize).clamp(1, n) - 1;
            v.get(k).copied().unwrap_or(f64::NAN)
        };
        Some(Stats {
            n,
            mean: v.iter().sum::<f64>() / n as f64,
            median: rank(0.5),
            p99: rank(0.99),
            max: v.last().copied().unwrap_or(f64::NAN),
        })
    }
}

impl RunRecord {
    /// Success as in the seed's Table II: grasped and placed, with no failure reported.
    pub fn succeeded(&self) -> bool {
        self.outcome.grasped && self.outcome.placed && self.outcome.failure.is_none()
    }

    /// Largest tracking error in rad over the run (0 when nothing was recorded).
    pub fn max_tracking_error_rad(&self) -> f64 {
        self.samples
            .iter()
            .map(Sample::tracking_error_rad)
            .filter(|e| e.is_finite())
            .fold(0.0, f64::max)
    }

    /// RMS tracking error in rad over the run.
    pub fn rms_tracking_error_rad(&self) -> Option<f64> {
        let errs: Vec<f64> = self
            .samples
            .iter()
            .map(Sample::tracking_error_rad)
            .filter(|e| e.is_finite())
            .collect();
        (!errs.is_empty())
            .then(|| (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt())
    }

    /// Largest |q − q_d| and RMS of q − q_d per joint over the run, rad (zeros without samples).
    pub fn tracking_per_joint(&self) -> ([f64; JOINTS], [f64; JOINTS]) {
        let mut max = [0.0; JOINTS];
        let mut sq = [0.0; JOINTS];
        let mut n = 0usize;
        for s in &self.samples {
            let e: [f64; JOINTS] = core::array::from_fn(|j| s.q_rad[j] - s.q_d_rad[j]);
            if e.iter().any(|x| !x.is_finite()) {
                continue;
            }
            n += 1;
            for j in 0..JOINTS {
                max[j] = f64::max(max[j], e[j].abs());
                sq[j] += e[j] * e[j];
            }
        }
        let rms = sq.map(|x| if n > 0 { (x / n as f64).sqrt() } else { 0.0 });
        (max, rms)
    }

    /// This run as a campaign trial.
    pub fn trial_summary(&self) -> TrialSummary {
        let (tracking_max, tracking_rms) = self.tracking_per_joint();
        TrialSummary {
            object: self.object.clone(),
            motion: self.motion.clone(),
            grasped: self.outcome.grasped,
            placed: self.outcome.placed,
            time_to_grasp_s: self.outcome.time_to_grasp_s,
            replans: self.outcome.replans,
            grasp_attempts: self.outcome.grasp_attempts,
            max_tracking_error_rad: self.max_tracking_error_rad(),
            failure: self.outcome.failure.clone(),
            host_steal_ms: None,
            max_external_torque_nm: None,
            clock: None,
            plant: None,
            tracking_max_rad: Some(tracking_max),
            tracking_rms_rad: Some(tracking_rms),
            sim_s: None,
            wall_s: None,
            lockstep_stalls: None,
            contacts: self.contact.as_ref().map(|c| c.contacts),
            min_clearance_m: self.contact.as_ref().map(|c| c.min_clearance_m),
        }
    }
}

/// One trial of a campaign, one object of the campaign JSON's `trials`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialSummary {
    /// Object phrase.
    pub object: String,
    /// Motion name.
    pub motion: String,
    /// Grasped.
    pub grasped: bool,
    /// Placed within tolerance.
    pub placed: bool,
    /// Time in s from the command to the grasp (`null` if not grasped).
    pub time_to_grasp_s: Option<f64>,
    /// Closed-loop replanning steps.
    pub replans: u32,
    /// Gripper close commands (1 = grasped at the first attempt; absent in older reports).
    #[serde(default)]
    pub grasp_attempts: u32,
    /// Largest tracking error in rad.
    pub max_tracking_error_rad: f64,
    /// Why it failed (`null` on success).
    pub failure: Option<String>,
    /// Hypervisor steal during the trial in ms (the rig's measurement of its host, absent where
    /// /proc/stat is not readable and in older reports): explains session losses and
    /// stale-input faults of a stalled VM.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host_steal_ms: Option<u64>,
    /// The controller's largest |τ_ext| per joint in the trial, N·m (its contact check's
    /// margin; absent in older reports).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_external_torque_nm: Option<[f64; 7]>,
    /// The clock the trial ran on, "realtime" or "lockstep" (absent in older reports).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clock: Option<String>,
    /// The mock robot's plant, "ideal", "realistic" or "harsh" (absent in older reports).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<String>,
    /// Largest |q − q_d| per joint A1..A7 over the trial, rad (absent in older reports).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking_max_rad: Option<[f64; 7]>,
    /// RMS of q − q_d per joint A1..A7 over the trial, rad (absent in older reports).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking_rms_rad: Option<[f64; 7]>,
    /// Trial time in s from the command to the end of the world loop: simulated in lockstep,
    /// elapsed in real time (absent in older reports).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim_s: Option<f64>,
    /// Wall time of the whole trial in s, set-up and report included (a wall-clock figure:
    /// it differs from run to run; absent in older reports).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_s: Option<f64>,
    /// Lockstep: answers not received within the wall-clock bound; 0 means the trial was
    /// deterministic (absent in real time and in older reports).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lockstep_stalls: Option<u64>,
    /// Contacts with the cell's obstacle (a trial with a post; absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contacts: Option<u32>,
    /// Smallest clearance to that obstacle in m (absent without one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_clearance_m: Option<f64>,
}

impl TrialSummary {
    /// Grasped and placed with no failure.
    pub fn succeeded(&self) -> bool {
        self.grasped && self.placed && self.failure.is_none()
    }
}

/// A campaign: `{"trials":[…],"success_rate":…}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignSummary {
    /// The trials in run order.
    pub trials: Vec<TrialSummary>,
    /// Successful trials / trials (0 for an empty campaign).
    pub success_rate: f64,
    /// Sum of the trials' `sim_s` (absent in older reports).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim_s: Option<f64>,
    /// Sum of the trials' `wall_s` (a wall-clock figure; absent in older reports).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_s: Option<f64>,
}

/// The seed's Table II rows (hardware, 10 objects × 5 trials): method, success rate,
/// closed-loop replanning.
pub const SEED_TABLE_II: [(&str, f64, bool); 4] = [
    ("AnyGrasp (seed, hardware, static)", 0.74, false),
    ("LGD (seed, hardware, static)", 0.46, false),
    ("VoxPoser (seed, hardware, static)", 0.66, false),
    ("Seed framework (hardware, moving)", 0.92, true),
];

impl CampaignSummary {
    /// Summarises trials; the success rate counts [`TrialSummary::succeeded`].
    pub fn from_trials(trials: Vec<TrialSummary>) -> Self {
        let ok = trials.iter().filter(|t| t.succeeded()).count();
        let success_rate = if trials.is_empty() {
            0.0
        } else {
            ok as f64 / trials.len() as f64
        };
        let sum = |f: fn(&TrialSummary) -> Option<f64>| -> Option<f64> {
            trials.iter().map(f).sum::<Option<f64>>()
        };
        let (sim_s, wall_s) = if trials.is_empty() {
            (None, None)
        } else {
            (sum(|t| t.sim_s), sum(|t| t.wall_s))
        };
        Self {
            trials,
            success_rate,
            sim_s,
            wall_s,
        }
    }

    /// Compact JSON, the campaign's `--json` output.
    pub fn to_json(&self) -> String {
        // Serialising plain structs of numbers, strings and options cannot fail; NaN becomes null.
        serde_json::to_string(self).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }

    /// Number of moving trials and how many of them replanned at least once.
    pub fn moving_replanned(&self) -> (usize, usize) {
        let moving: Vec<&TrialSummary> = self
            .trials
            .iter()
            .filter(|t| t.motion != "static")
            .collect();
        let replanned = moving.iter().filter(|t| t.replans > 0).count();
        (moving.len(), replanned)
    }

    /// Failure reasons with their counts, most frequent first.
    pub fn failure_counts(&self) -> Vec<(String, usize)> {
        let mut counts: Vec<(String, usize)> = Vec::new();
        for f in self.trials.iter().filter_map(|t| t.failure.as_ref()) {
            match counts.iter_mut().find(|(r, _)| r == f) {
                Some((_, n)) => *n += 1,
                None => counts.push((f.clone(), 1)),
            }
        }
        counts.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        counts
    }

    /// Markdown: this campaign next to the seed's Table II, then per-trial rows and failures.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let (moving, replanned) = self.moving_replanned();
        let ok = self.trials.iter().filter(|t| t.succeeded()).count();
        let _ = writeln!(s, "| Method | Success rate | Closed-loop replanning |");
        let _ = writeln!(s, "|---|---|---|");
        for (name, rate, replan) in SEED_TABLE_II {
            let _ = writeln!(
                s,
                "| {name} | {rate:.2} | {} |",
                if replan { "yes" } else { "no" }
            );
        }
        let _ = writeln!(
            s,
            "| lbrgrasp (HIL, {} trials, {ok} ok) | {:.2} | {} ({replanned}/{moving} moving trials) |",
            self.trials.len(),
            self.success_rate,
            if moving > 0 && replanned == moving { "yes" } else { "partly" },
        );
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "| # | Object | Motion | Grasped | Placed | Time to grasp (s) | Replans | Max tracking error (rad) | Failure |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
        for (i, t) in self.trials.iter().enumerate() {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {:.4} | {} |",
                i + 1,
                t.object,
                t.motion,
                yes_no(t.grasped),
                yes_no(t.placed),
                t.time_to_grasp_s
                    .map_or("–".to_string(), |v| format!("{v:.2}")),
                t.replans,
                t.max_tracking_error_rad,
                t.failure.as_deref().unwrap_or("–"),
            );
        }
        let failures = self.failure_counts();
        if !failures.is_empty() {
            let _ = writeln!(s, "\nFailures by reason:\n");
            for (r, n) in failures {
                let _ = writeln!(s, "- {n} × {r}");
            }
        }
        if let Some((max, rms)) = self.tracking() {
            let row = |v: &[f64; 7]| v.map(|x| format!("{:.2}", x * 1e3)).join(" | ");
            let _ = writeln!(s, "\nTracking error per joint over all trials (mrad):\n");
            let _ = writeln!(s, "| | A1 | A2 | A3 | A4 | A5 | A6 | A7 |");
            let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
            let _ = writeln!(s, "| max | {} |", row(&max));
            let _ = writeln!(s, "| RMS | {} |", row(&rms));
        }
        s
    }

    /// Largest |q − q_d| per joint over all trials and the RMS over all trials (root of the
    /// mean of the trials' mean squares), rad; `None` if no trial carries the figures.
    pub fn tracking(&self) -> Option<([f64; 7], [f64; 7])> {
        let with: Vec<&TrialSummary> = self
            .trials
            .iter()
            .filter(|t| t.tracking_max_rad.is_some() && t.tracking_rms_rad.is_some())
            .collect();
        if with.is_empty() {
            return None;
        }
        let mut max = [0.0f64; 7];
        let mut ms = [0.0f64; 7];
        for t in &with {
            let (m, r) = (
                t.tracking_max_rad.unwrap_or_default(),
                t.tracking_rms_rad.unwrap_or_default(),
            );
            for j in 0..7 {
                max[j] = max[j].max(m[j]);
                ms[j] += r[j] * r[j] / with.len() as f64;
            }
        }
        Some((max, ms.map(f64::sqrt)))
    }
}

fn yes_no(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}

/// Writes `bytes` to `path` atomically: temporary file in the same folder, `fsync`, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    with_atomic_path(path, |tmp| {
        let mut f = std::fs::File::create(tmp).map_err(io_err(tmp))?;
        f.write_all(bytes).map_err(io_err(tmp))?;
        f.sync_all().map_err(io_err(tmp))
    })
}

/// Runs `write` on a temporary path beside `path` (same extension, so encoders that look at it
/// pick the right format), then renames it into place; removes the temporary file on error.
fn with_atomic_path(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), ReportError>,
) -> Result<(), ReportError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}{ext}", std::process::id()));
    let result = write(&tmp).and_then(|()| {
        // A plot is written by the encoder; make it durable before it becomes visible.
        std::fs::File::open(&tmp)
            .and_then(|f| f.sync_all())
            .map_err(io_err(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io_err(path))
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// The font family every plot uses, registered once from the embedded bytes.
const FONT: &str = "sans-serif";

fn register_font() -> Result<(), ReportError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, ttf_noto_sans::REGULAR).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(ReportError::Font)
    }
}

/// The files of a run report.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportFiles {
    /// `report.md`.
    pub report_md: PathBuf,
    /// `trace.csv`.
    pub trace_csv: PathBuf,
    /// The PNG plots.
    pub plots: Vec<PathBuf>,
}

/// Plot file names, in the order they appear in `report.md`.
pub const PLOT_FILES: [&str; 5] = [
    "q_vs_qd.png",
    "tracking_error.png",
    "path_top.png",
    "solve_times.png",
    "cycle_latency.png",
];

/// The header of `trace.csv`.
pub fn csv_header() -> String {
    let mut cols: Vec<String> = vec!["t_s".into()];
    cols.extend((1..=JOINTS).map(|j| format!("q{j}_rad")));
    cols.extend((1..=JOINTS).map(|j| format!("qd{j}_rad")));
    cols.push("tracking_error_rad".into());
    cols.extend(["tcp_x_m", "tcp_y_m", "tcp_z_m"].map(String::from));
    cols.extend(["object_x_m", "object_y_m", "object_z_m"].map(String::from));
    cols.push("fri_quality".into());
    cols.join(",")
}

/// `trace.csv` contents.
pub fn trace_csv(record: &RunRecord) -> String {
    let mut s = csv_header();
    s.push('\n');
    for x in &record.samples {
        let _ = write!(s, "{:.6}", x.t_s);
        for v in x.q_rad.iter().chain(x.q_d_rad.iter()) {
            let _ = write!(s, ",{v:.6}");
        }
        let _ = write!(s, ",{:.6}", x.tracking_error_rad());
        for v in &x.tcp_m {
            let _ = write!(s, ",{v:.6}");
        }
        match x.object_m {
            Some(o) => o.iter().for_each(|v| {
                let _ = write!(s, ",{v:.6}");
            }),
            None => s.push_str(",,,"),
        }
        let _ = writeln!(s, ",{}", x.fri_quality);
    }
    s
}

fn fmt_stats(st: Option<Stats>, scale: f64, unit: &str) -> String {
    match st {
        Some(st) => format!(
            "{:.3} / {:.3} / {:.3} {unit} (n = {})",
            st.median * scale,
            st.p99 * scale,
            st.max * scale,
            st.n
        ),
        None => "no data".to_string(),
    }
}

const QUALITY_NAMES: [&str; 4] = ["POOR", "FAIR", "GOOD", "EXCELLENT"];

/// `report.md` contents.
pub fn report_markdown(record: &RunRecord) -> String {
    let mut s = String::new();
    let o = &record.outcome;
    let duration = record.samples.last().map_or(0.0, |x| x.t_s);
    let _ = writeln!(s, "# HIL run `{}`\n", record.name);
    let _ = writeln!(
        s,
        "Object **{}**, motion **{}**, seed {}, {:.2} s recorded.\n",
        record.object, record.motion, record.seed, duration
    );
    let verdict = if record.succeeded() {
        "**grasped and placed**".to_string()
    } else {
        format!(
            "**failed**: {}",
            o.failure.as_deref().unwrap_or(match (o.grasped, o.placed) {
                (false, _) => "not grasped",
                (true, false) => "not placed",
                _ => "unknown",
            })
        )
    };
    let _ = writeln!(s, "Result: {verdict}.\n");
    let _ = writeln!(s, "| Metric | Value |\n|---|---|");
    for (k, v) in metric_rows(record) {
        let _ = writeln!(s, "| {k} | {v} |");
    }
    if let Some(c) = &record.contact {
        let _ = writeln!(
            s,
            "| Contact with the {} / smallest clearance | {} / {:.4} m at {:.2} s |",
            c.obstacle, c.contacts, c.min_clearance_m, c.min_at_s
        );
    }
    write_plots_and_events(&mut s, record);
    s
}

/// The FRI quality over the trace: its lowest level and the share of EXCELLENT samples.
fn quality_text(q: &[Sample]) -> String {
    let min_q = q.iter().map(|x| x.fri_quality).min();
    let excellent = q.iter().filter(|x| x.fri_quality >= 3).count();
    match min_q {
        Some(m) => format!(
            "lowest {}, EXCELLENT in {:.1} % of samples",
            QUALITY_NAMES
                .get(usize::from(m))
                .copied()
                .unwrap_or("invalid"),
            100.0 * excellent as f64 / q.len().max(1) as f64
        ),
        None => "no data".to_string(),
    }
}

/// The metrics table of `report.md`.
fn metric_rows(record: &RunRecord) -> [(&'static str, String); 8] {
    let o = &record.outcome;
    [
        (
            "Success rate",
            format!("{:.2}", if record.succeeded() { 1.0 } else { 0.0 }),
        ),
        (
            "Closed-loop replanning",
            format!("{} ({} replans)", yes_no(o.replans > 0), o.replans),
        ),
        (
            "Time to grasp",
            o.time_to_grasp_s
                .map_or("–".into(), |v| format!("{v:.2} s")),
        ),
        (
            "Tracking error max / RMS",
            format!(
                "{:.4} / {} rad",
                record.max_tracking_error_rad(),
                record
                    .rms_tracking_error_rad()
                    .map_or("–".into(), |v| format!("{v:.4}"))
            ),
        ),
        (
            "Solve time median / p99 / max",
            fmt_stats(Stats::of(record.solve_times_s.iter().copied()), 1e3, "ms"),
        ),
        (
            "Controller cycle latency median / p99 / max",
            fmt_stats(Stats::of(record.cycle_latency_s.iter().copied()), 1e6, "µs"),
        ),
        ("FRI quality", quality_text(&record.samples)),
        ("Events", record.events.len().to_string()),
    ]
}

/// The plots, the events and the link to the trace.
fn write_plots_and_events(s: &mut String, record: &RunRecord) {
    let _ = writeln!(s, "\n## Plots\n");
    let captions = [
        "Joint positions q (measured) and q_d (reference)",
        "Tracking error max_i |q_i - q_d,i|",
        "TCP path and object path, top view",
        "MP-TrajOpt solve times",
        "Controller cycle latency",
    ];
    for (file, cap) in PLOT_FILES.iter().zip(captions) {
        let _ = writeln!(s, "![{cap}]({file})\n");
    }
    let _ = writeln!(s, "## Events\n");
    if record.events.is_empty() {
        let _ = writeln!(s, "none");
    }
    for e in &record.events {
        let _ = writeln!(s, "- {:8.3} s `{}` {}", e.t_s, e.kind, e.detail);
    }
    let _ = writeln!(s, "\nRaw robot-side signals: [trace.csv](trace.csv).");
}

/// Writes the run report into `dir` (created if missing): the plots and `trace.csv` first,
/// `report.md` last, each atomically.
pub fn write_report(record: &RunRecord, dir: &Path) -> Result<ReportFiles, ReportError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    register_font()?;
    let plots: Vec<PathBuf> = PLOT_FILES.iter().map(|f| dir.join(f)).collect();
    let mut it = plots.iter();
    let mut next = || it.next().cloned().unwrap_or_else(|| dir.join("extra.png"));
    plot_q(record, &next())?;
    plot_tracking(record, &next())?;
    plot_path(record, &next())?;
    plot_histogram(
        &record.solve_times_s,
        1e3,
        "MP-TrajOpt solve time",
        "ms",
        &next(),
    )?;
    plot_histogram(
        &record.cycle_latency_s,
        1e6,
        "Controller cycle latency",
        "µs",
        &next(),
    )?;
    let trace_csv_path = dir.join("trace.csv");
    write_atomic(&trace_csv_path, trace_csv(record).as_bytes())?;
    let report_md = dir.join("report.md");
    write_atomic(&report_md, report_markdown(record).as_bytes())?;
    Ok(ReportFiles {
        report_md,
        trace_csv: trace_csv_path,
        plots,
    })
}

/// Writes `campaign.json` and `campaign.md` into `dir`, atomically.
pub fn write_campaign(summary: &CampaignSummary, dir: &Path) -> Result<(), ReportError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    write_atomic(&dir.join("campaign.json"), summary.to_json().as_bytes())?;
    write_atomic(&dir.join("campaign.md"), summary.markdown().as_bytes())
}

/// Keeps at most `max` evenly spaced items (plots need no more points than pixels).
fn decimate<T: Copy>(v: &[T], max: usize) -> impl Iterator<Item = T> + '_ {
    let stride = v.len().div_ceil(max.max(1)).max(1);
    v.iter().step_by(stride).copied()
}

/// `[lo, hi]` of the finite values, widened so it is never empty.
fn finite_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

/// Axis tick text with one decimal and no "-0.0".
fn tick(v: f64) -> String {
    let v = if v.abs() < 5e-3 { 0.0 } else { v };
    format!("{v:.1}")
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

fn draw_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area<'_>) -> Result<(), String>,
) -> Result<(), ReportError> {
    let file = path.display().to_string();
    with_atomic_path(path, |tmp| {
        let root = BitMapBackend::new(tmp, size).into_drawing_area();
        let result = root
            .fill(&WHITE)
            .map_err(|e| e.to_string())
            .and_then(|()| draw(&root))
            .and_then(|()| root.present().map_err(|e| e.to_string()));
        result.map_err(|message| ReportError::Plot {
            file: file.clone(),
            message,
        })
    })
}

fn no_data(area: &Area<'_>) -> Result<(), String> {
    let (w, h) = area.dim_in_pixel();
    area.draw(&Text::new(
        "no data",
        (w as i32 / 2 - 40, h as i32 / 2),
        (FONT, 28).into_font().color(&BLACK),
    ))
    .map_err(|e| e.to_string())
}

const MAX_POINTS: usize = 4000;

/// A captioned chart over `x` × `y` filling `area`, in the layout of the single-chart plots.
fn captioned_chart<'a, 'b>(
    area: &'a Area<'b>,
    caption: &str,
    caption_size: u32,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<TopChart<'a, 'b>, String> {
    ChartBuilder::on(area)
        .caption(caption, (FONT, caption_size))
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(x, y)
        .map_err(|e| e.to_string())
}

/// Draws the mesh of a single-chart plot with its axis descriptions; `style` sets the rest
/// (label formatters).
fn draw_mesh<'b>(
    chart: &mut TopChart<'_, 'b>,
    x_desc: &str,
    y_desc: &str,
    style: impl FnOnce(&mut MeshStyle<'_, '_, RangedCoordf64, RangedCoordf64, BitMapBackend<'b>>),
) -> Result<(), String> {
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(x_desc)
        .y_desc(y_desc)
        .label_style((FONT, 18))
        .axis_desc_style((FONT, 20));
    style(&mut mesh);
    mesh.draw().map_err(|e| e.to_string())
}

/// A position tick label in m ([`tick`]).
fn tick_label(v: &f64) -> String {
    tick(*v)
}

/// A count label.
fn count_label(c: &f64) -> String {
    format!("{c:.0}")
}

fn plot_q(record: &RunRecord, path: &Path) -> Result<(), ReportError> {
    let samples = &record.samples;
    draw_png(path, (1400, 1800), |root| {
        let root = root
            .titled("Joint positions: q (blue) vs q_d (red)", (FONT, 30))
            .map_err(|e| e.to_string())?;
        if samples.is_empty() {
            return no_data(&root);
        }
        let t = finite_range(samples.iter().map(|x| x.t_s));
        for (j, area) in root.split_evenly((JOINTS, 1)).iter().enumerate() {
            let y = finite_range(samples.iter().flat_map(|x| {
                [
                    x.q_rad.get(j).copied().unwrap_or(f64::NAN),
                    x.q_d_rad.get(j).copied().unwrap_or(f64::NAN),
                ]
            }));
            let mut chart = ChartBuilder::on(area)
                .margin(6)
                .x_label_area_size(if j + 1 == JOINTS { 40 } else { 20 })
                .y_label_area_size(80)
                .build_cartesian_2d(t.0..t.1, y.0..y.1)
                .map_err(|e| e.to_string())?;
            chart
                .configure_mesh()
                .y_desc(format!("q{} (rad)", j + 1))
                .x_desc(if j + 1 == JOINTS { "t (s)" } else { "" })
                .label_style((FONT, 16))
                .axis_desc_style((FONT, 18))
                .y_labels(4)
                .draw()
                .map_err(|e| e.to_string())?;
            let series = |f: fn(&Sample) -> &[f64; JOINTS]| {
                decimate(samples, MAX_POINTS).filter_map(move |x| {
                    let v = f(&x).get(j).copied()?;
                    v.is_finite().then_some((x.t_s, v))
                })
            };
            chart
                .draw_series(LineSeries::new(series(|x| &x.q_d_rad), RED.stroke_width(2)))
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(LineSeries::new(series(|x| &x.q_rad), BLUE.stroke_width(1)))
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    })
}

/// [`draw_png`] of a plot over `samples`: "no data" when there are none.
fn draw_samples_png(
    path: &Path,
    size: (u32, u32),
    samples: &[Sample],
    draw: impl FnOnce(&Area<'_>, &[Sample]) -> Result<(), String>,
) -> Result<(), ReportError> {
    draw_png(path, size, |root| {
        if samples.is_empty() {
            no_data(root)
        } else {
            draw(root, samples)
        }
    })
}

fn plot_tracking(record: &RunRecord, path: &Path) -> Result<(), ReportError> {
    draw_samples_png(path, (1400, 700), &record.samples, |root, samples| {
        let t = finite_range(samples.iter().map(|x| x.t_s));
        let (_, hi) = finite_range(samples.iter().map(|x| 1e3 * x.tracking_error_rad()));
        let mut chart = captioned_chart(
            root,
            "Tracking error max_i |q_i - q_d,i|",
            30,
            t.0..t.1,
            0.0..hi.max(1e-3),
        )?;
        draw_mesh(&mut chart, "t (s)", "tracking error (mrad)", |_| {})?;
        chart
            .draw_series(LineSeries::new(
                decimate(samples, MAX_POINTS)
                    .map(|x| (x.t_s, 1e3 * x.tracking_error_rad()))
                    .filter(|p| p.1.is_finite()),
                BLUE.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?;
        Ok(())
    })
}

fn plot_path(record: &RunRecord, path: &Path) -> Result<(), ReportError> {
    draw_samples_png(path, (1000, 1000), &record.samples, |root, samples| {
        let (half, cx, cy) = top_view_square(record);
        // Plot with base y to the left as seen from above the robot: horizontal axis is -y.
        let mut chart = captioned_chart(
            root,
            "Top view: TCP path (blue) and object path (orange)",
            28,
            (cy + half)..(cy - half),
            (cx - half)..(cx + half),
        )?;
        draw_mesh(
            &mut chart,
            "base y (m), left is +y",
            "base x (m), forward",
            |m| {
                m.x_label_formatter(&tick_label)
                    .y_label_formatter(&tick_label);
            },
        )?;
        if let Some(o) = record.outline {
            draw_outline(&mut chart, o)?;
        }
        draw_top_paths(&mut chart, samples)?;
        chart
            .configure_series_labels()
            .label_font((FONT, 18))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|e| e.to_string())?;
        Ok(())
    })
}

/// The top view's chart: base y horizontal, base x vertical, in m.
type TopChart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Half-width and centre (base x, y) of the square top view: the paths, the outline and the
/// robot base at equal scale on both axes.
fn top_view_square(record: &RunRecord) -> (f64, f64, f64) {
    let samples = &record.samples;
    let xs = samples
        .iter()
        .flat_map(|x| [Some(x.tcp_m[0]), x.object_m.map(|o| o[0])])
        .flatten();
    let ys = samples
        .iter()
        .flat_map(|x| [Some(x.tcp_m[1]), x.object_m.map(|o| o[1])])
        .flatten();
    let rects: Vec<[f64; 4]> = record
        .outline
        .map(|o| vec![o.place_box_m, o.workspace_m])
        .unwrap_or_default();
    // The robot base (origin) is always in view, to orient the reader.
    let xs = xs
        .chain(rects.iter().flat_map(|r| [r[0], r[1]]))
        .chain([0.0]);
    let ys = ys
        .chain(rects.iter().flat_map(|r| [r[2], r[3]]))
        .chain([0.0]);
    let (x0, x1) = finite_range(xs);
    let (y0, y1) = finite_range(ys);
    // Equal scale on both axes: a top view must not distort the paths.
    let half = 0.5 * (x1 - x0).max(y1 - y0);
    (half, 0.5 * (x0 + x1), 0.5 * (y0 + y1))
}

/// The workspace and the place box.
fn draw_outline(chart: &mut TopChart<'_, '_>, o: TopViewOutline) -> Result<(), String> {
    let green = RGBColor(0, 150, 60);
    let grey = RGBColor(120, 120, 120);
    // (y, x) corners: the horizontal axis is base y.
    let closed = |r: [f64; 4]| {
        vec![
            (r[2], r[0]),
            (r[3], r[0]),
            (r[3], r[1]),
            (r[2], r[1]),
            (r[2], r[0]),
        ]
    };
    chart
        .draw_series(std::iter::once(PathElement::new(
            closed(o.workspace_m),
            grey.stroke_width(1),
        )))
        .map_err(|e| e.to_string())?
        .label("workspace")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(1)));
    chart
        .draw_series(std::iter::once(PathElement::new(
            closed(o.place_box_m),
            green.stroke_width(3),
        )))
        .map_err(|e| e.to_string())?
        .label("place box")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], green.stroke_width(3)));
    Ok(())
}

/// The object's and the TCP's paths, the robot base and the TCP's start.
fn draw_top_paths(chart: &mut TopChart<'_, '_>, samples: &[Sample]) -> Result<(), String> {
    let orange = RGBColor(230, 120, 0);
    chart
        .draw_series(LineSeries::new(
            decimate(samples, MAX_POINTS)
                .filter_map(|x| x.object_m)
                .map(|o| (o[1], o[0]))
                .filter(|p| p.0.is_finite() && p.1.is_finite()),
            orange.stroke_width(3),
        ))
        .map_err(|e| e.to_string())?
        .label("object")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], orange.stroke_width(3)));
    chart
        .draw_series(LineSeries::new(
            decimate(samples, MAX_POINTS)
                .map(|x| (x.tcp_m[1], x.tcp_m[0]))
                .filter(|p| p.0.is_finite() && p.1.is_finite()),
            BLUE.stroke_width(2),
        ))
        .map_err(|e| e.to_string())?
        .label("TCP")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
    chart
        .draw_series(std::iter::once(TriangleMarker::new(
            (0.0, 0.0),
            10,
            BLACK.filled(),
        )))
        .map_err(|e| e.to_string())?
        .label("robot base")
        .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, BLACK.filled()));
    if let Some(first) = samples.first() {
        chart
            .draw_series(std::iter::once(Circle::new(
                (first.tcp_m[1], first.tcp_m[0]),
                6,
                BLUE.filled(),
            )))
            .map_err(|e| e.to_string())?
            .label("TCP start")
            .legend(|(x, y)| Circle::new((x + 10, y), 5, BLUE.filled()));
    }
    Ok(())
}

fn plot_histogram(
    values_s: &[f64],
    scale: f64,
    title: &str,
    unit: &str,
    path: &Path,
) -> Result<(), ReportError> {
    let v: Vec<f64> = values_s
        .iter()
        .map(|x| x * scale)
        .filter(|x| x.is_finite())
        .collect();
    draw_png(path, (1200, 700), |root| {
        if v.is_empty() {
            return no_data(root);
        }
        let (lo, hi) = finite_range(v.iter().copied());
        let lo = lo.max(0.0);
        const BINS: usize = 40;
        let width = (hi - lo) / BINS as f64;
        let mut counts = [0u32; BINS];
        for x in &v {
            let k = (((x - lo) / width).floor().max(0.0) as usize).min(BINS - 1);
            if let Some(c) = counts.get_mut(k) {
                *c += 1;
            }
        }
        let top = counts.iter().copied().max().unwrap_or(1).max(1);
        let st = Stats::of(v.iter().copied());
        let caption = match st {
            Some(st) => format!(
                "{title}: median {:.3}, p99 {:.3}, max {:.3} {unit} (n = {})",
                st.median, st.p99, st.max, st.n
            ),
            None => title.to_string(),
        };
        let mut chart = captioned_chart(root, &caption, 26, lo..hi, 0.0..(f64::from(top) * 1.1))?;
        let x_desc = format!("{} ({unit})", title.to_lowercase());
        draw_mesh(&mut chart, &x_desc, "count", |m| {
            m.y_label_formatter(&count_label);
        })?;
        chart
            .draw_series(counts.iter().enumerate().map(|(k, &c)| {
                let x0 = lo + width * k as f64;
                Rectangle::new(
                    [(x0, 0.0), (x0 + width, f64::from(c))],
                    BLUE.mix(0.7).filled(),
                )
            }))
            .map_err(|e| e.to_string())?;
        Ok(())
    })
}
