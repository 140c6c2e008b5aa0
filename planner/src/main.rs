//! `lbr-planner`: the planner daemon and its command-line tools.
//!
//! Thin on purpose: argument parsing and dispatch live in `cli/` (one module per subcommand); the
//! logic lives in the libraries where tests can reach it.

mod cli;

fn main() -> std::process::ExitCode {
    cli::run()
}
