//! `lbr-planner say "<text>" [--prefix P] [--timeout S]`: sends one command on
//! `planner/command` and prints the daemon's answer from `planner/status`.
//!
//! Output: one line `<state> <reason>: <message>`. Exit 0 when the daemon accepted the command,
//! 2 when it refused it (not understood, rejected) or did not answer within the timeout.

use lbrgrasp_planner::filter::MonoNs;
use lbrgrasp_planner::ipc::{Bus, Prefix};
use lbrgrasp_shared::msg::{
    self, FailureCode, PlannerCommand, PlannerStatus, TaskStateCode, DEFAULT_PREFIX,
};
use std::time::Duration;

use super::{CliError, CliResult};

/// Arguments of `lbr-planner say`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The command, e.g. "Please grasp the orange drill".
    text: String,
    /// Service prefix of the daemon.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    prefix: String,
    /// Seconds to wait for the answer.
    #[arg(long, default_value_t = 3.0)]
    timeout: f64,
}

/// Sends the command and waits for the reply.
pub fn run(args: &Args) -> CliResult {
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        return Err(CliError(
            "--timeout must be a positive number of seconds".into(),
        ));
    }
    let prefix = Prefix::new(&args.prefix)?;
    let bus = Bus::new(&format!("lbr-planner-say-{}", std::process::id()), prefix)?;
    let status = bus.subscriber::<PlannerStatus>(&msg::SERVICE_PLANNER_STATUS)?;
    let command = bus.publisher::<PlannerCommand>(&msg::SERVICE_PLANNER_COMMAND)?;
    // Unique enough among concurrent senders: pid in the high bits, time in the low ones.
    let seq = (u64::from(std::process::id()) << 32) | (MonoNs::now().0 & 0xFFFF_FFFF) | 1;
    let cmd = PlannerCommand::new(seq, &args.text)?;
    let start = MonoNs::now();
    let mut sent = false;
    while MonoNs::now().secs_since(start) < args.timeout {
        if !sent {
            // Delivered only to connected subscribers: retry until the daemon is reached.
            sent = command.send(cmd)? > 0;
        }
        while let Some(s) = status.recv()? {
            if s.in_reply_to == seq {
                return answer(&s);
            }
        }
        bus.wait(Duration::from_millis(2))?;
    }
    Err(CliError(if sent {
        format!(
            "no answer from the planner on \"{}/…\" within {} s",
            args.prefix, args.timeout
        )
    } else {
        format!("no planner listening on \"{}/…\"", args.prefix)
    }))
}

fn answer(s: &PlannerStatus) -> CliResult {
    let (state, failure) = s.validate()?;
    let text = s.message.as_str().unwrap_or("<invalid text>");
    let line = format!("{state:?} {failure:?}: {text}");
    match failure {
        FailureCode::NotUnderstood | FailureCode::Rejected => Err(CliError(line)),
        _ if state == TaskStateCode::Failed && failure != FailureCode::Cancelled => {
            Err(CliError(line))
        }
        _ => {
            println!("{line}");
            Ok(())
        }
    }
}
