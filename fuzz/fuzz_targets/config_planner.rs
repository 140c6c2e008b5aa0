//! Fuzz target for the planner's configuration loader (`PlannerConfig::from_toml`, the
//! `lbr-planner run --config` file): any UTF-8 text (invalid bytes replaced).
//!
//! Checks: nothing panics; errors carry a message; an accepted configuration builds the daemon
//! (`Core::new` with the analytic IK and a real MP-TrajOpt optimiser of its replanning period),
//! i.e. validation accepts nothing the daemon then refuses or panics on.
#![no_main]

use lbrgrasp_planner::daemon::{AnalyticIk, Core, MpcOptimizer, PlannerConfig};
use lbrgrasp_planner::mpc::Params;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    match PlannerConfig::from_toml(&text) {
        Err(e) => assert!(!e.to_string().is_empty()),
        Ok(cfg) => {
            let mut params = Params::iiwa14();
            params.h_s = cfg.daemon.sample_period_s;
            params.replan_s = cfg.daemon.replan_period_s;
            // The optimiser may refuse a period (its own validation); the daemon must not panic.
            if let Ok(opt) = MpcOptimizer::new(params) {
                let kin = AnalyticIk::new(&cfg.tcp, cfg.daemon.joint_limit_margin_rad);
                if let Err(e) = Core::new(cfg, opt, kin) {
                    panic!("validated planner config refused by the daemon: {e}");
                }
            }
        }
    }
});
