//! `chain-bench`: one role of the rig's tick chain on a chosen transport
//! (iceoryx2 or UDP loopback), started four times by `rig bench`. The
//! roles and the protocol are in `rig::bench::chain`; this is its shell.

use std::process::ExitCode;

use clap::Parser;
use rig::bench::chain::ChainArgs;

fn main() -> ExitCode {
    let args = ChainArgs::parse();
    match args.run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("{}: error: {error}", args.name());
            ExitCode::FAILURE
        }
    }
}
