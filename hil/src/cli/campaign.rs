//! `lbr-hil campaign`: N rig trials over objects × motions ([`crate::runs::campaign`]); progress per
//! trial on stderr; the campaign JSON (`{"trials":[…],"success_rate":…}`) on stdout with `--json`, the summary table otherwise. The
//! JSON and the table are also written to `<dir>/campaign.{json,md}`. Exit 0 when the campaign
//! ran (whatever its success rate), 2 when it could not.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::cli::rig_args::{out_dir, stop_flag, TrialArgs};
use crate::runs::campaign::{run_campaign, CampaignSpec};

/// Arguments of `campaign`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Number of trials (50 = the seed's 10 objects × 5).
    #[arg(long, default_value_t = 50)]
    pub trials: usize,
    /// Index of the first trial in the campaign's plan (trial i: object i mod 10, motion
    /// (i div 10 + i mod 10) mod 5 of linear, circular, random walk, moved once, static).
    #[arg(long, default_value_t = 0)]
    pub first: usize,
    /// Seed of trial 0 (trial i uses seed + i).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Factor on every trial's object speed.
    #[arg(long, default_value_t = 1.0)]
    pub speed_scale: f64,
    /// Print the campaign JSON (every trial and the success rate) on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Campaign folder (default: target/hil/campaign-<unix seconds>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Trial time limit, the robot's quality window, binaries, configuration, robot thread.
    #[command(flatten)]
    pub trial: TrialArgs,
}

/// Runs `lbr-hil campaign`.
pub fn run(a: Args) -> ExitCode {
    if a.trials == 0
        || !(a.speed_scale.is_finite() && a.speed_scale >= 0.0)
        || !a.trial.timeout_ok()
    {
        eprintln!("lbr-hil campaign: need --trials ≥ 1, --speed-scale ≥ 0, --timeout-s > 0");
        return ExitCode::from(2);
    }
    let vision = match a.trial.vision.transport(a.trial.clock) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("lbr-hil campaign: {e}");
            return ExitCode::from(2);
        }
    };
    let paths = match a.trial.rig.paths() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("lbr-hil campaign: {e}");
            return ExitCode::from(2);
        }
    };
    let spec = CampaignSpec {
        first: a.first,
        trials: a.trials,
        seed: a.seed,
        speed_scale: a.speed_scale,
        timeout_s: a.trial.timeout_s,
        dir: out_dir(a.out, "campaign"),
        robot_priority: a.trial.rig.robot_priority(),
        quality_window_ms: a.trial.quality_window_ms,
        plant: a.trial.plant,
        clock: a.trial.clock,
        vision,
    };
    let stop = stop_flag();
    let started = std::time::Instant::now();
    let mut progress = |line: &str| eprintln!("{line}");
    match run_campaign(&paths, &spec, &stop, &mut progress) {
        Err(e) => {
            eprintln!("lbr-hil campaign: {e}");
            ExitCode::from(2)
        }
        Ok(r) => {
            let (moving, moved) = r.summary.moving_replanned();
            eprintln!(
                "campaign: {} trials, success rate {:.3}, replanned in {moved}/{moving} moving \
                 trials, safety stops {}, session losses {}, {:.0} s; {}",
                r.summary.trials.len(),
                r.summary.success_rate,
                r.results.iter().flatten().filter(|t| t.safety_stop).count(),
                r.results
                    .iter()
                    .flatten()
                    .map(|t| t.session_losses)
                    .sum::<u64>(),
                started.elapsed().as_secs_f64(),
                spec.dir.join("campaign.json").display()
            );
            if a.json {
                println!("{}", r.summary.to_json());
            } else {
                println!("{}", r.summary.markdown());
            }
            ExitCode::SUCCESS
        }
    }
}
