//! Command line of `lbr-planner <subcommand>`: one module per subcommand, each with an `Args`
//! type (clap) and a `run(&Args) -> Result<(), CliError>`.
//!
//! Exit codes: 0 on success, 2 on any error (bad arguments, bad input values, unreadable model),
//! with exactly one line on stderr. `--help` / `--version` print to stdout and exit 0.
//!
//! To add a subcommand: add `mod name;`, a variant to [`Command`] and its arm in [`run`].

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod ik;
mod model;
mod plan;
mod run;
mod say;

/// An error for the user: printed as one line, exit code 2.
#[derive(Debug)]
pub struct CliError(pub String);

impl<E: std::error::Error> From<E> for CliError {
    fn from(e: E) -> Self {
        CliError(e.to_string())
    }
}

/// Result of one subcommand.
pub type CliResult = Result<(), CliError>;

#[derive(Debug, Parser)]
#[command(
    name = "lbr-planner",
    version,
    about = "lbrgrasp planner: runs the grasp planner daemon, sends it commands, and answers robot \
             model, inverse-kinematics and trajectory-planning queries offline"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the robot model's flange pose, Jacobian, gravity torques, mass matrix or inverse
    /// dynamics at one joint state.
    Model(model::Args),
    /// Print the analytic inverse-kinematics solutions of a flange pose within the joint
    /// limits, one per feasible arm branch, the one nearest a seed first.
    Ik(ik::Args),
    /// Plan a joint motion offline with MP-TrajOpt (one step, or the receding-horizon loop to
    /// the goal) and print its duration, solve times and samples.
    Plan(plan::Args),
    /// Run the planner daemon: it takes commands ("grasp the orange drill"), asks vision for
    /// the object, tracks it, and streams trajectory segments to the controller and commands to
    /// the gripper until SIGINT/SIGTERM.
    Run(run::Args),
    /// Send a command to a running planner daemon and print its answer.
    Say(say::Args),
}

/// Collapses a message onto one line (clap's and some library errors span several).
fn one_line(msg: &str) -> String {
    // clap appends a usage block after a blank line; the first paragraph says what is wrong.
    let first = msg.split("\n\n").next().unwrap_or(msg);
    first.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Parses the command line, runs the subcommand and maps the outcome to an exit code.
pub fn run() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) {
                // Help and version are not errors.
                let _ = e.print();
                return ExitCode::SUCCESS;
            }
            let msg = one_line(&e.render().to_string());
            let msg = msg.strip_prefix("error: ").unwrap_or(&msg);
            eprintln!("lbr-planner: error: {msg}");
            return ExitCode::from(2);
        }
    };
    let result = match &cli.command {
        Command::Model(args) => model::run(args),
        Command::Ik(args) => ik::run(args),
        Command::Plan(args) => plan::run(args),
        Command::Run(args) => run::run(args),
        Command::Say(args) => say::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError(msg)) => {
            eprintln!("lbr-planner: error: {}", one_line(&msg));
            ExitCode::from(2)
        }
    }
}

/// Parses `a,b,c,…` into exactly `N` finite numbers; `flag` names the option in messages.
pub fn parse_vector<const N: usize>(flag: &str, text: &str) -> Result<[f64; N], CliError> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(CliError(format!(
            "{flag}: expected {N} comma-separated numbers, got {}",
            parts.len()
        )));
    }
    let mut out = [0.0; N];
    for (i, (o, p)) in out.iter_mut().zip(&parts).enumerate() {
        let v: f64 = p
            .parse()
            .map_err(|_| CliError(format!("{flag}: element {} (`{p}`) is not a number", i + 1)))?;
        if !v.is_finite() {
            return Err(CliError(format!(
                "{flag}: element {} is {v}, not a finite number",
                i + 1
            )));
        }
        *o = v;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectors_parse_strictly() {
        assert_eq!(
            parse_vector::<3>("--q", "1, -2,3e-1").unwrap(),
            [1.0, -2.0, 0.3]
        );
        assert!(parse_vector::<3>("--q", "1,2")
            .unwrap_err()
            .0
            .contains("got 2"));
        assert!(parse_vector::<3>("--q", "1,2,x")
            .unwrap_err()
            .0
            .contains("`x`"));
        assert!(parse_vector::<3>("--q", "1,NaN,3")
            .unwrap_err()
            .0
            .contains("finite"));
        assert!(parse_vector::<3>("--q", "1,inf,3").is_err());
        assert!(parse_vector::<3>("--q", "").is_err());
    }

    #[test]
    fn messages_become_one_line() {
        assert_eq!(one_line("a\n  b\n\nUsage: x\n"), "a b");
    }
}
