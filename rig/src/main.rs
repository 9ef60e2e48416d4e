//! `rig`: the quadrig command line. Parses the command line, runs the
//! verb's command (`command/<verb>.rs`) and turns a failure into one
//! `error:` line and its exit code (`cli/exit_code.rs`: 0 success; 2 bad
//! input (command line or scenario file); 3 an output could not be
//! written; 4 the run itself failed; 130 `rig run` interrupted).

mod cli;
mod command;

use std::process::ExitCode;

use clap::Parser;

use cli::{Cli, Command, Failure};

fn main() -> ExitCode {
    // Before any thread starts: the mallopt(3) settings are process-wide.
    rig::rerun::keep_large_buffers_in_heap();
    match execute(Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("error: {}", rig::error_line(&failure.error));
            ExitCode::from(failure.code)
        }
    }
}

fn execute(command: Command) -> Result<(), Failure> {
    match command {
        Command::Sim(args) => command::sim::execute(args),
        Command::Compare(args) => command::compare::execute(args),
        Command::Run(args) => command::run::execute(args),
        Command::Bench(args) => command::bench::execute(args),
        Command::CanLoad(args) => command::can_load::execute(args),
        Command::CanScan(args) => command::can_scan::execute(args),
        Command::CanParam(args) => command::can_param::execute(args),
        Command::EscSim(args) => command::esc_sim::execute(args),
        Command::EscTest(args) => command::esc_test::execute(args),
        Command::EscCalibrate(args) => command::esc_calibrate::execute(args),
        Command::Report(args) => command::report::execute(args),
    }
}
