//! `esc-bridge`: the ESC side of the rig as a process.
//!
//! `--esc sim` (the only backend until the CAN issue) answers motor command
//! k with the simulated ESC bank's rotor speeds for the step k → k+1, then
//! wakes the plant. On a stop or any failure it commands zero before it
//! exits (the simulated motors spin down; with CAN ESCs, in the next issue,
//! that is a zero RawCommand).

use clap::Parser;
use rig::process::{RunArgs, relay_loop, run_process};
use rig::sim::build_esc;
use rig_ipc::ipc::CHAIN_BUFFER;
use rig_msgs::{EscFeedback, MotorCommand, ProcessRole, services};

/// ESC backends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum EscBackend {
    /// The simulated ESC bank (first-order motors, RawCommand quantisation).
    Sim,
}

// Counts every allocation so the run reports its tick loop's (zero).
#[global_allocator]
static ALLOCATOR: rig_ipc::alloc::CountingAllocator = rig_ipc::alloc::CountingAllocator;

#[derive(Parser)]
#[command(name = "esc-bridge", version, about = "quadrig ESC bridge process")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// ESC backend.
    #[arg(long, value_enum, default_value = "sim")]
    esc: EscBackend,
}

const ROLE: ProcessRole = ProcessRole::EscBridge;

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let EscBackend::Sim = args.esc;
    run_process(
        ROLE,
        &args.run,
        |shell, run| {
            let bank = build_esc(&run.scenario);
            let commands = shell
                .node
                .subscriber::<MotorCommand>(services::MOTOR_COMMAND, CHAIN_BUFFER)?;
            let output = shell
                .node
                .publisher::<EscFeedback>(services::ESC_FEEDBACK)?;
            let plant = shell.node.waker(ProcessRole::Plant)?;
            Ok((bank, commands, output, plant))
        },
        |shell, run, start, (mut bank, commands, output, plant)| {
            let outcome = relay_loop(
                shell,
                run,
                start,
                ROLE,
                (&commands, ProcessRole::Controller),
                (&output, "ESC feedback"),
                &plant,
                |command| bank.update(command),
            );
            if outcome.is_err() {
                // Failsafe on any failure or stop: the ESCs get a zero
                // command before the bridge goes quiet (simulated bank: its
                // motors spin down; CAN ESCs: a zero RawCommand, after which
                // their own command timeout also fires).
                eprintln!("esc-bridge: commanding zero");
                bank.update(&MotorCommand::default());
            }
            outcome
        },
    )
}
