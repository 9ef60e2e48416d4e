//! The launcher's children: the four rig processes and `esc-sim`, each
//! started on its handover in its own process group, watched, stopped and
//! always reaped.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use rig_ipc::ipc::{self, Transport};
use rig_msgs::{Health, ProcessRole, ProcessState, RunCommand, RunControl, RunMode, Stamp};
use serde::Serialize;

use crate::resolve::ResolvedRun;
use esc_bridge::setup::CanSetup;
use rig_ipc::handover::{self, Handover, HandoverError, RunPlan};

use super::{CanLaunch, EmulatorStartFailure, LaunchError, interrupted, output_error};

/// How long stopped children get to exit before they are killed.
pub(super) const STOP_GRACE: Duration = Duration::from_millis(500);

/// A bridge with CAN ESCs gets its stop sequence's length more: killing it
/// midway would leave the ESCs armed.
fn grace(role: ProcessRole, can: bool) -> Duration {
    if role == ProcessRole::EscBridge && can {
        STOP_GRACE + Duration::from_micros(esc_bridge::bridge::STOP_SEQUENCE_US)
    } else {
        STOP_GRACE
    }
}

/// The bridge on CAN ESCs in realtime listens to the bus before it reports
/// ready ([`esc_bridge::bring_up`]): its ready deadline is that much later,
/// and a second more, so that its own refusal, named, comes first.
fn listening(role: ProcessRole, run: &ResolvedRun, can: bool) -> Duration {
    if role == ProcessRole::EscBridge && can && run.plan.mode == RunMode::Realtime {
        let wall_per_sim = run.plan.period_ns as f64 / rig_msgs::TICK_PERIOD_NS as f64;
        Duration::from_micros(
            (esc_bridge::bring_up::LISTEN_MAX_US as f64 * wall_per_sim).ceil() as u64,
        ) + Duration::from_secs(1)
    } else {
        Duration::ZERO
    }
}

/// One spawned process.
pub(super) struct Process {
    pub(super) role: ProcessRole,
    pub(super) child: Child,
    pub(super) exit: Option<ExitStatus>,
    pub(super) health: Option<Health>,
    pub(super) log: PathBuf,
    /// How long it gets to exit once stopped.
    pub(super) grace: Duration,
    /// How much longer than the others it gets to report ready.
    pub(super) listening: Duration,
    /// Its resident memory over the run.
    pub(super) rss: super::memory::RssJson,
}

impl Process {
    pub(super) fn poll_exit(&mut self) {
        if self.exit.is_none()
            && let Ok(Some(status)) = self.child.try_wait()
        {
            self.exit = Some(status);
        }
    }

    pub(super) fn state(&self) -> Option<ProcessState> {
        self.health
            .and_then(|health| ProcessState::from_code(health.state).ok())
    }

    pub(super) fn describe_exit(&self) -> String {
        use std::os::unix::process::ExitStatusExt;
        match self.exit {
            Some(status) => match (status.code(), status.signal()) {
                (Some(code), _) => format!("exited with status {code}"),
                // SIGBUS from a shared-memory page tmpfs could not back.
                (None, Some(libc::SIGBUS)) => format!(
                    "was killed by signal {} (SIGBUS: is {} full?)",
                    libc::SIGBUS,
                    ipc::SHARED_MEMORY_DIR
                ),
                (None, Some(signal)) => format!("was killed by signal {signal}"),
                _ => "exited".to_string(),
            },
            None => "is running".to_string(),
        }
    }

    pub(super) fn last_log_line(&self) -> Option<String> {
        last_log_line(&self.log)
    }
}

/// The binary `name` beside the running one (the workspace builds every
/// binary into one folder).
pub fn sibling_binary(name: &str) -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
        .join(name)
}

pub(super) fn binary_path(role: ProcessRole) -> PathBuf {
    sibling_binary(role.name())
}

/// The running `esc-sim`.
pub(super) struct Emulator {
    pub(super) child: Child,
    pub(super) log: PathBuf,
    pub(super) exit: Option<ExitStatus>,
    /// How long it may take to stop: asked in realtime while its motors
    /// still follow a non-zero command (the bridge died), it holds them
    /// until its command timeout, as an ESC does.
    pub(super) grace: Duration,
}

impl Emulator {
    pub(super) fn poll_exit(&mut self) {
        if self.exit.is_none()
            && let Ok(Some(status)) = self.child.try_wait()
        {
            self.exit = Some(status);
        }
    }

    pub(super) fn last_log_line(&self) -> Option<String> {
        last_log_line(&self.log)
    }

    /// SIGTERM, its grace period, SIGKILL; always reaped.
    pub(super) fn stop(&mut self) {
        self.poll_exit();
        if self.exit.is_none() {
            if let Ok(pid) = i32::try_from(self.child.id()) {
                // SAFETY: sending a signal to our own child's pid.
                unsafe {
                    libc::kill(pid, libc::SIGTERM);
                }
            }
            let deadline = Instant::now() + self.grace;
            while Instant::now() < deadline && self.exit.is_none() {
                std::thread::sleep(Duration::from_millis(2));
                self.poll_exit();
            }
            if self.exit.is_none() {
                let _ = self.child.kill();
            }
        }
        if let Ok(status) = self.child.wait() {
            self.exit.get_or_insert(status);
        }
    }
}

/// Starts `esc-sim` and waits until it listens on the interface.
pub(super) fn start_emulator(
    run: &ResolvedRun,
    can: &CanLaunch,
    interface: &str,
    logs_dir: &Path,
    ready_timeout: Duration,
) -> Result<Emulator, LaunchError> {
    let log = logs_dir.join("esc-sim.log");
    let mut setup = run.scenario.emulator_setup(interface.to_string());
    setup.mode = run.plan.mode;
    setup.period_us = run.plan.period_ns / 1000;
    setup.status_rate_hz = can.status_rate_hz;
    if run.plan.mode == RunMode::Lockstep {
        // In lockstep the emulated ESCs are stepped by the rig's commands,
        // so a gap between commands is the rig waiting, and the rig's own
        // stall limit (`--timeout-ms`) is the one that applies: with the
        // ESCs' 200 ms default a host that pauses the rig for longer (an
        // emulated VM under load does) stops the motors mid-run and the
        // run stops being a function of its commands.
        setup.command_timeout_ms = run.plan.input_timeout_ms;
    }
    setup.emulator_config()?;
    let description = logs_dir.join("esc-sim.run.toml");
    handover::write_toml(&setup, &description).map_err(|source| LaunchError::Handover {
        process: "esc-sim",
        source,
    })?;
    let args_out = vec!["--run".to_string(), description.display().to_string()];
    let child = spawn_child("esc-sim", &sibling_binary("esc-sim"), &args_out, &log)?;
    let mut emulator = Emulator {
        child,
        log,
        exit: None,
        grace: STOP_GRACE + setup.stop_hold(),
    };
    let deadline = Instant::now() + ready_timeout;
    loop {
        let text = std::fs::read_to_string(&emulator.log).unwrap_or_default();
        if text.lines().any(|line| line.starts_with("esc-sim: ready")) {
            return Ok(emulator);
        }
        emulator.poll_exit();
        let failed = emulator.exit.is_some() || Instant::now() >= deadline;
        if failed || interrupted().is_some() {
            let failure = match emulator.exit {
                Some(status) => EmulatorStartFailure::Exited(status),
                None => EmulatorStartFailure::NotListening {
                    waited_s: ready_timeout.as_secs(),
                },
            };
            let last_line = emulator.last_log_line();
            emulator.stop();
            return Err(LaunchError::EmulatorStart {
                interface: interface.to_string(),
                failure,
                last_line,
            });
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Warnings go to each process's log; the user sees the first few of each
/// here (refused real-time requests, deadline misses) and where the rest are.
pub(super) fn surface_warnings(processes: &[Process]) {
    const SHOWN: usize = 3;
    for process in processes {
        let Ok(text) = std::fs::read_to_string(&process.log) else {
            continue;
        };
        let warnings: Vec<&str> = text
            .lines()
            .filter(|line| line.contains("warning:"))
            .collect();
        for line in warnings.iter().take(SHOWN) {
            eprintln!("{line}");
        }
        if warnings.len() > SHOWN {
            eprintln!(
                "{}: {} more warnings in {}",
                process.role.name(),
                warnings.len() - SHOWN,
                process.log.display()
            );
        }
    }
}

/// Writes `role`'s handover next to its log and starts it on it.
pub(super) fn spawn(
    role: ProcessRole,
    run: &ResolvedRun,
    can: Option<CanSetup>,
    logs_dir: &Path,
) -> Result<Process, LaunchError> {
    let log = logs_dir.join(format!("{}.log", role.name()));
    let grace = grace(role, can.is_some());
    let listening = listening(role, run, can.is_some());
    let handover_path = logs_dir.join(format!("{}.run.toml", role.name()));
    let plan = run.plan_for(role);
    let scenario = &run.scenario;
    let written = match role {
        ProcessRole::Plant => write_handover(&handover_path, plan, scenario.plant_setup()),
        ProcessRole::Disturbance => {
            write_handover(&handover_path, plan, scenario.disturbance_setup())
        }
        ProcessRole::Controller => {
            write_handover(&handover_path, plan, scenario.controller_setup()?)
        }
        ProcessRole::EscBridge | ProcessRole::Launcher => {
            write_handover(&handover_path, plan, scenario.esc_setup(can))
        }
    };
    written.map_err(|source| LaunchError::Handover {
        process: role.name(),
        source,
    })?;
    let child_args = ["--run".to_string(), handover_path.display().to_string()];
    let child = spawn_child(role.name(), &binary_path(role), &child_args, &log)?;
    Ok(Process {
        role,
        child,
        exit: None,
        health: None,
        log,
        grace,
        listening,
        rss: Default::default(),
    })
}

pub(super) fn write_handover<C: Serialize + serde::de::DeserializeOwned>(
    path: &Path,
    run: RunPlan,
    process: C,
) -> Result<(), HandoverError> {
    Handover { run, process }.write(path)
}

/// Starts a child in its own process group (a Ctrl-C reaches only the
/// launcher), stderr to `log`, killed by the kernel if the launcher dies.
pub(super) fn spawn_child(
    name: &'static str,
    path: &Path,
    args: &[String],
    log: &Path,
) -> Result<Child, LaunchError> {
    use std::os::unix::process::CommandExt;
    let log_file = File::create(log).map_err(output_error(log))?;
    let mut command = Command::new(path);
    command
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::from(log_file))
        .process_group(0);
    // SAFETY: between fork and exec only prctl is called, which is
    // async-signal-safe. If the launcher dies (even by SIGKILL), the kernel
    // kills the child, so no orphan runs out its ticks alone.
    unsafe {
        command.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    command.spawn().map_err(|source| LaunchError::Spawn {
        process: name,
        path: path.to_path_buf(),
        source,
    })
}

/// The last non-empty line a child wrote to its log.
pub(super) fn last_log_line(log: &Path) -> Option<String> {
    let text = std::fs::read_to_string(log).ok()?;
    text.lines()
        .rev()
        .find(|line| !line.trim().is_empty())
        .map(str::to_string)
}

pub(super) fn send_control(
    control: &iceoryx2::port::publisher::Publisher<Transport, RunControl, ()>,
    wakers: &[ipc::Waker],
    message: RunControl,
) -> Result<(), ipc::IpcError> {
    ipc::send(control, message, "run control")?;
    for waker in wakers {
        waker.wake()?;
    }
    Ok(())
}

/// Stops every child still running, kills what does not exit within the
/// grace period, and reaps all of them.
pub(super) fn stop_and_reap(
    control: &iceoryx2::port::publisher::Publisher<Transport, RunControl, ()>,
    wakers: &[ipc::Waker],
    processes: &mut [Process],
    tick: u64,
) {
    for process in processes.iter_mut() {
        process.poll_exit();
    }
    if processes.iter().any(|process| process.exit.is_none()) {
        let stop = RunControl {
            stamp: Stamp::new(tick, tick),
            command: RunCommand::Stop as u32,
            ..Default::default()
        };
        if let Err(error) = send_control(control, wakers, stop) {
            eprintln!("rig: cannot send stop: {error}");
        }
        let longest = processes
            .iter()
            .filter(|process| process.exit.is_none())
            .map(|process| process.grace)
            .max()
            .unwrap_or(STOP_GRACE);
        let deadline = Instant::now() + longest;
        while Instant::now() < deadline
            && processes.iter_mut().any(|process| {
                process.poll_exit();
                process.exit.is_none()
            })
        {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    for process in processes.iter_mut() {
        if process.exit.is_none() {
            let _ = process.child.kill();
        }
        if let Ok(status) = process.child.wait() {
            process.exit.get_or_insert(status);
        }
    }
}
