//! `lbr-hil` command line: one module per subcommand, each with its own `Args` and `run`.
//!
//! To add a subcommand: create `cli/<name>.rs` with `pub struct Args` (clap `Args`) and
//! `pub fn run(args: Args) -> ExitCode`, add `pub mod <name>;` and a variant to [`Command`], and
//! one arm to [`run()`].

use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub mod campaign;
pub mod faults;
pub mod mock_fri;
pub mod rig_args;
pub mod run;
pub mod soak;

/// The hardware-in-the-loop rig of lbrgrasp.
#[derive(Debug, Parser)]
#[command(name = "lbr-hil", version, about)]
pub struct Cli {
    /// What to run.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Mock FRI robot: the robot side of KUKA FRI over UDP, with dynamics and fault injection.
    MockFri(mock_fri::Args),
    /// One grasp-and-place trial on the full rig (real controller and planner processes).
    Run(run::Args),
    /// N rig trials over objects × motions; issue 7's JSON with --json.
    Campaign(campaign::Args),
    /// Issue 8's fault scenarios on the full rig; `{"scenarios":[…]}` with --json.
    Faults(faults::Args),
    /// Grasp after grasp on the rig with random faults for --minutes; counts at the end.
    Soak(soak::Args),
}

/// Run the parsed command line.
pub fn run(cli: Cli) -> ExitCode {
    match cli.command {
        Command::MockFri(a) => mock_fri::run(a),
        Command::Run(a) => run::run(a),
        Command::Campaign(a) => campaign::run(a),
        Command::Faults(a) => faults::run(a),
        Command::Soak(a) => soak::run(a),
    }
}
