//! `lbr-planner run [--config FILE] [--prefix P]`: the planner daemon (`planner::daemon`). Runs
//! until SIGINT/SIGTERM; one start-up line on stderr.

use lbrgrasp_planner::daemon::{self, AnalyticIk, Core, MpcOptimizer, PlannerConfig};
use lbrgrasp_planner::ipc::{Bus, Prefix};

use super::CliResult;

/// Arguments of `lbr-planner run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Planner configuration (TOML). Default: the configuration built into the binary (the
    /// repository's config/planner.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<String>,
    /// Service prefix; overrides `prefix` of the config.
    #[arg(long)]
    prefix: Option<String>,
}

/// Runs the daemon.
pub fn run(args: &Args) -> CliResult {
    let cfg = match &args.config {
        Some(path) => PlannerConfig::load(path)?,
        None => PlannerConfig::embedded()?,
    };
    let prefix = Prefix::new(args.prefix.as_deref().unwrap_or(&cfg.prefix))?;
    let opt = MpcOptimizer::new(cfg.mpc_params())?;
    let kin = AnalyticIk::new(&cfg.tcp, cfg.daemon.joint_limit_margin_rad);
    let mut core = Core::new(cfg, opt, kin)?;
    let bus = Bus::new("lbr-planner", prefix.clone())?;
    eprintln!(
        "lbr-planner: running on \"{}/…\" (config {})",
        prefix.as_str(),
        args.config.as_deref().unwrap_or("built in")
    );
    daemon::run(&bus, &mut core, |_| false)?;
    Ok(())
}
