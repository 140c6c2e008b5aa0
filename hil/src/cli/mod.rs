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
pub mod vision;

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
    /// Runs the mock KUKA robot on its own: the Sunrise side of FRI over UDP, with dynamics,
    /// link faults and connection-quality judgement. It starts the overlay once the connection
    /// is good (--wait-for-overlay: stays in MONITORING_READY) and prints period statistics at
    /// the end.
    MockFri(mock_fri::Args),
    /// Runs one grasp-and-place trial on the full rig (mock robot, scene, gripper and camera
    /// here; the real controller and planner as child processes) and writes its report folder.
    Run(run::Args),
    /// Runs N rig trials over the ten objects × five motions and prints the success rate and a
    /// table per trial (the campaign JSON with --json).
    Campaign(campaign::Args),
    /// Runs the fault scenarios on the rig, one fault per trial, and judges whether the system
    /// survived each (`{"scenarios":[…]}` with --json).
    Faults(faults::Args),
    /// Runs grasp after grasp on the rig with random link and vision faults for --minutes and
    /// prints the counts (grasps, safety stops, session losses, crashes).
    Soak(soak::Args),
    /// Runs the vision stand-in as its own process that talks only zenoh (ROS 2 wire format):
    /// answers /lbr/vision_query and publishes vision_msgs/msg/Detection3DArray, as a vision
    /// host would (`run --vision-transport zenoh` starts it; needs the `zenoh` feature).
    Vision(vision::Args),
}

/// Run the parsed command line.
pub fn run(cli: Cli) -> ExitCode {
    match cli.command {
        Command::MockFri(a) => mock_fri::run(a),
        Command::Run(a) => run::run(a),
        Command::Campaign(a) => campaign::run(a),
        Command::Faults(a) => faults::run(a),
        Command::Soak(a) => soak::run(a),
        Command::Vision(a) => vision::run(a),
    }
}
