//! The optional realtime soak of `rig bench`, after what the machine itself
//! allows: an empty loop paced like the plant, for as long and with the
//! same scheduling request, then the four-process rig in realtime.

use rig_ipc::realtime::{self, RealtimeOptions, TimerBaseline};

use super::lockstep::{launch_measured, rig_argv};
use super::{BenchError, BenchOptions};
use crate::launch::RunTiming;

/// The timer baseline and the realtime run of `options.realtime_s`
/// seconds; both `None` when it is 0.
pub(super) fn soak(
    options: &BenchOptions<'_>,
    scenario_arg: &str,
    id: u16,
) -> Result<(Option<TimerBaseline>, Option<RunTiming>), BenchError> {
    let BenchOptions {
        spin_us,
        realtime_s,
        sched_fifo,
        out,
        ..
    } = *options;
    // Not `<= 0.0`: a NaN duration skips the soak too.
    let soak = realtime_s > 0.0;
    if !soak {
        return Ok((None, None));
    }
    let ticks = (realtime_s * 1000.0).round() as u64;
    let realtime_options = RealtimeOptions {
        sched_fifo_priority: sched_fifo,
        ..Default::default()
    };
    let baseline = std::thread::spawn(move || {
        let warnings = realtime::apply(&realtime_options);
        realtime::timer_baseline(
            ticks,
            rig_msgs::TICK_PERIOD_NS,
            // The plant's margin, none without a spin budget.
            if spin_us == 0 {
                0
            } else {
                rig_ipc::shell::PLANT_TIMER_MARGIN.as_nanos() as u64
            },
        )
        .map(|baseline| (baseline, warnings))
    })
    .join()
    .map_err(|_| BenchError::TimerPanicked)?
    .map_err(BenchError::TimerBaseline)?;
    for warning in &baseline.1 {
        eprintln!("timer baseline: warning: {warning}");
    }
    eprintln!(
        "timer baseline: {} misses in {ticks} ticks, lateness p99.9 {:.0} µs",
        baseline.0.misses, baseline.0.lateness.p999_us
    );
    let mut extra = vec!["--mode".to_string(), "realtime".to_string()];
    if let Some(priority) = sched_fifo {
        extra.extend(["--sched-fifo".to_string(), priority.to_string()]);
    }
    let argv = rig_argv(scenario_arg, id, spin_us, realtime_s, &extra);
    let realtime = launch_measured(argv, &out.join("realtime"), true, None)?;
    Ok((Some(baseline.0), Some(realtime)))
}
