//! `lbr-hil`: the hardware-in-the-loop rig. Thin: parsing and dispatch; the logic lives in the
//! library (`lbrgrasp_hil::cli`).
use clap::Parser;

fn main() -> std::process::ExitCode {
    lbrgrasp_hil::cli::run(lbrgrasp_hil::cli::Cli::parse())
}
