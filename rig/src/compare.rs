//! `rig compare` and `rig report`: every attitude law on the same scenario
//! and seed, a markdown table and a figure; and the results section of the
//! README generated from all shipped scenarios.
//!
//! Controllers compared: `adrc` (the paper's nonlinear ADRC), `ladrc` (its
//! linear, bandwidth-parameterised form), `pid` (attitude PID at the same
//! closed-loop bandwidth ωc — the fair baseline) and `pid-weak` (PD + weak
//! integral, the kind of baseline ADRC papers usually beat).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use controller_proc::ControllerKind;

use crate::metrics::{AttitudeAxisMetrics, RunMetrics};
use crate::plot::{Series, comparison_figure};
use crate::rerun::{Delivery, RecorderError, RerunRecorder, RerunSession};
use crate::run::{RunError, RunOptions, RunResult, run};
use crate::scenario::{AttitudeAxis, Scenario};

/// Why a comparison failed.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error("{controller}: {source}")]
    Run {
        controller: &'static str,
        #[source]
        source: RunError,
    },
    #[error("cannot write {path}: {message}")]
    Output { path: PathBuf, message: String },
    #[error("{controller}: {source}")]
    Rerun {
        controller: &'static str,
        #[source]
        source: RecorderError,
    },
}

/// Results of one scenario under every controller.
pub struct Comparison {
    pub scenario: Scenario,
    pub runs: Vec<(ControllerKind, RunResult)>,
}

/// What a comparison writes.
#[derive(Clone, Copy, Debug)]
pub struct CompareOutput<'a> {
    /// Folder for `comparison.md`, `comparison.png` and one sub-folder per
    /// controller with its `metrics.json`.
    pub dir: &'a Path,
    /// Also write each controller's `telemetry.csv` (large: ~10 MB per
    /// 30 s run); `rig report` leaves it out.
    pub telemetry: bool,
}

/// Runs every controller; with `output`, writes the table, the figure and
/// the per-controller run files; with `rerun`, records each controller
/// under its name (the session's blueprint must list those prefixes).
pub fn compare(
    scenario: &Scenario,
    output: Option<CompareOutput<'_>>,
    rerun: Option<&RerunSession>,
) -> Result<Comparison, CompareError> {
    let out_dir = output.map(|output| output.dir);
    let mut runs = Vec::with_capacity(ControllerKind::ALL.len());
    for kind in ControllerKind::ALL {
        let variant = scenario.with_controller(kind);
        let dir = out_dir.map(|dir| dir.join(kind.name()));
        let rerun_failed = |source| CompareError::Rerun {
            controller: kind.name(),
            source,
        };
        let mut recorder = rerun
            .map(|session| {
                RerunRecorder::new(
                    session,
                    kind.name(),
                    &scenario.vehicle,
                    Delivery::Backpressure,
                    false,
                )
            })
            .transpose()
            .map_err(rerun_failed)?;
        let mut record_error = None;
        let mut on_record = |record: &crate::sim::TickRecord| {
            if let Some(recorder) = recorder.as_mut()
                && record_error.is_none()
                && let Err(error) = recorder.push(record)
            {
                record_error = Some(error);
            }
        };
        let result = run(
            &variant,
            RunOptions {
                out_dir: dir.as_deref(),
                telemetry: output.is_some_and(|output| output.telemetry),
                trace: out_dir.is_some(),
                progress: None,
                observer: Some(&mut on_record),
            },
        )
        .map_err(|source| CompareError::Run {
            controller: kind.name(),
            source,
        })?;
        if let Some(error) = record_error {
            return Err(rerun_failed(error));
        }
        if let Some(recorder) = recorder {
            recorder.finish().map_err(rerun_failed)?;
        }
        runs.push((kind, result));
    }
    let comparison = Comparison {
        scenario: scenario.clone(),
        runs,
    };
    if let Some(dir) = out_dir {
        let table_path = dir.join("comparison.md");
        let text = format!(
            "# {}\n\n{}\n\n{}\n",
            scenario.scenario.name,
            scenario.scenario.description,
            comparison.markdown_table()
        );
        std::fs::write(&table_path, text).map_err(|error| CompareError::Output {
            path: table_path.clone(),
            message: error.to_string(),
        })?;
        let figure_path = dir.join("comparison.png");
        let series: Vec<Series<'_>> = comparison
            .runs
            .iter()
            .map(|(kind, result)| Series {
                label: kind.name(),
                trace: &result.trace,
            })
            .collect();
        let title = format!(
            "{} — ADRC vs PID (seed {})",
            scenario.scenario.name, scenario.scenario.seed
        );
        comparison_figure(&figure_path, &title, &series).map_err(|message| {
            CompareError::Output {
                path: figure_path.clone(),
                message,
            }
        })?;
    }
    Ok(comparison)
}

fn axis_metrics(metrics: &RunMetrics, axis: AttitudeAxis) -> &AttitudeAxisMetrics {
    match axis {
        AttitudeAxis::Roll => &metrics.roll,
        AttitudeAxis::Pitch => &metrics.pitch,
        AttitudeAxis::Yaw => &metrics.yaw,
    }
}

fn position_rmse_m(metrics: &RunMetrics) -> f64 {
    metrics
        .x
        .rmse_m
        .hypot(metrics.y.rmse_m)
        .hypot(metrics.z.rmse_m)
}

fn recovery(seconds: Option<f64>) -> String {
    seconds.map_or_else(|| "not recovered".to_string(), |s| format!("{s:.3}"))
}

/// ADRC's scores over the baselines' on the focus axis (< 1: ADRC better).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ratios {
    pub peak_vs_pid: f64,
    pub rms_vs_pid: f64,
    pub position_vs_pid: f64,
    pub peak_vs_weak: f64,
}

impl Ratios {
    /// "0.48 (ADRC better)" for peak, RMS and position against the fair
    /// PID, then the bare ratio against the weak PID.
    fn cells(&self) -> [String; 4] {
        let judged = |ratio: f64| format!("{ratio:.2} ({})", verdict(ratio));
        [
            judged(self.peak_vs_pid),
            judged(self.rms_vs_pid),
            judged(self.position_vs_pid),
            format!("{:.2}", self.peak_vs_weak),
        ]
    }
}

/// Within ±5 % is called a tie: below that the difference is in the noise of
/// tuning choices, not a property of the control law.
fn verdict(ratio: f64) -> &'static str {
    if ratio < 0.95 {
        "ADRC better"
    } else if ratio > 1.05 {
        "PID better"
    } else {
        "about equal"
    }
}

impl Comparison {
    /// ADRC against the equal-bandwidth and the weak PID.
    pub fn ratios(&self) -> Option<Ratios> {
        let axis = self.scenario.metrics.focus_axis;
        let adrc = self.metrics_of(ControllerKind::Adrc)?;
        let pid = self.metrics_of(ControllerKind::Pid)?;
        let weak = self.metrics_of(ControllerKind::PidWeak)?;
        let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
        let peak = |metrics: &RunMetrics| axis_metrics(metrics, axis).peak_deviation_rad.abs();
        Some(Ratios {
            peak_vs_pid: ratio(peak(adrc), peak(pid)),
            rms_vs_pid: ratio(
                axis_metrics(adrc, axis).rms_rad,
                axis_metrics(pid, axis).rms_rad,
            ),
            position_vs_pid: ratio(position_rmse_m(adrc), position_rmse_m(pid)),
            peak_vs_weak: ratio(peak(adrc), peak(weak)),
        })
    }

    fn metrics_of(&self, kind: ControllerKind) -> Option<&RunMetrics> {
        self.runs
            .iter()
            .find(|(k, _)| *k == kind)
            .map(|(_, result)| &result.metrics)
    }

    /// The per-controller table plus a one-line verdict ADRC vs fair PID.
    pub fn markdown_table(&self) -> String {
        let axis = self.scenario.metrics.focus_axis;
        let name = axis.name();
        let mut text = String::new();
        let _ = writeln!(
            text,
            "| controller | {name} peak [°] | {name} RMS [°] | {name} IAE [°·s] | {name} recovery [s] | \
             position RMSE [m] | ∫τ² dt [N²m²s] | saturated [%] |"
        );
        let _ = writeln!(text, "|---|---:|---:|---:|---:|---:|---:|---:|");
        for (kind, result) in &self.runs {
            let metrics = &result.metrics;
            let axis_metrics = axis_metrics(metrics, axis);
            let effort = metrics.roll.control_effort_n2_m2_s
                + metrics.pitch.control_effort_n2_m2_s
                + metrics.yaw.control_effort_n2_m2_s;
            let _ = writeln!(
                text,
                "| {} | {:.4} | {:.4} | {:.5} | {} | {:.4} | {:.4} | {:.2} |",
                kind.name(),
                axis_metrics.peak_deviation_rad.abs().to_degrees(),
                axis_metrics.rms_rad.to_degrees(),
                axis_metrics.iae_rad_s.to_degrees(),
                recovery(axis_metrics.recovery_time_s),
                position_rmse_m(metrics),
                effort,
                metrics.saturated_percent,
            );
        }
        let landing = self.scenario.reference.needs_deck();
        let touchdowns: Vec<String> = self
            .runs
            .iter()
            .filter_map(|(kind, result)| {
                result.metrics.touchdown.as_ref().map(|touchdown| {
                    format!(
                        "{} {:.3} m/s at {:.3} s",
                        kind.name(),
                        touchdown.relative_vz_m_s,
                        touchdown.time_s
                    )
                })
            })
            .collect();
        if !touchdowns.is_empty() {
            // In a scenario that is not a landing, touching the ground is a crash.
            let what = if landing {
                "Touchdown"
            } else {
                "Crashed into the ground"
            };
            let _ = writeln!(
                text,
                "\n{what} (vertical speed relative to the surface; the scores above stop there): {}.",
                touchdowns.join(", ")
            );
        }
        if let Some(ratios) = self.ratios() {
            let [peak, rms, position, weak] = ratios.cells();
            let _ = writeln!(
                text,
                "\nADRC / equal-bandwidth PID: {name} peak ×{peak}, {name} RMS ×{rms}, \
                 position RMSE ×{position}. ADRC / PD+weak-I: {name} peak ×{weak}."
            );
        }
        text
    }
}

/// Markers around the generated section of the README.
pub const README_BEGIN: &str =
    "<!-- results:begin (generated by `rig report`; do not edit by hand) -->";
pub const README_END: &str = "<!-- results:end -->";

/// All `*.toml` files of a folder, sorted by name.
pub fn scenario_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|entry| entry.ok().map(|entry| entry.path()))
        .filter(|path| path.extension().is_some_and(|ext| ext == "toml"))
        .collect();
    files.sort();
    Ok(files)
}

/// The generated results section for a set of comparisons.
pub fn results_section(comparisons: &[Comparison], figures_dir: Option<&str>) -> String {
    let mut text = String::new();
    let _ = writeln!(text, "{README_BEGIN}");
    let _ = writeln!(
        text,
        "\nSummary: ADRC's score divided by the equal-bandwidth PID's (below 1: ADRC better; \
         within 0.95–1.05: about equal), on each scenario's focus axis.\n"
    );
    let _ = writeln!(
        text,
        "| scenario | axis | peak ADRC/PID | RMS ADRC/PID | position RMSE ADRC/PID | peak ADRC/PD+weak-I |"
    );
    let _ = writeln!(text, "|---|---|---:|---:|---:|---:|");
    for comparison in comparisons {
        if let Some(ratios) = comparison.ratios() {
            let [peak, rms, position, weak] = ratios.cells();
            let _ = writeln!(
                text,
                "| `{}` | {} | {peak} | {rms} | {position} | {weak} |",
                comparison.scenario.scenario.name,
                comparison.scenario.metrics.focus_axis.name(),
            );
        }
    }
    for comparison in comparisons {
        let meta = &comparison.scenario.scenario;
        let _ = writeln!(
            text,
            "\n#### `{}` (seed {})\n\n{}\n",
            meta.name, meta.seed, meta.description
        );
        text.push_str(&comparison.markdown_table());
        if let Some(dir) = figures_dir {
            let _ = writeln!(text, "\n![{0}]({dir}/{0}/comparison.png)", meta.name);
        }
    }
    let _ = writeln!(text, "\n{README_END}");
    text
}

/// Replaces the generated section of `readme` with `section`.
pub fn splice_readme(readme: &str, section: &str) -> Result<String, String> {
    let begin = readme
        .find(README_BEGIN)
        .ok_or_else(|| format!("README has no line `{README_BEGIN}`"))?;
    let end = readme
        .find(README_END)
        .ok_or_else(|| format!("README has no line `{README_END}`"))?;
    if end < begin {
        return Err("README results markers are out of order".to_string());
    }
    let after = &readme[end + README_END.len()..];
    Ok(format!(
        "{}{}{}",
        &readme[..begin],
        section.trim_end(),
        after
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splice_replaces_only_the_marked_section() {
        let readme = format!("intro\n{README_BEGIN}\nold\n{README_END}\noutro\n");
        let section = format!("{README_BEGIN}\nnew\n{README_END}\n");
        let spliced = splice_readme(&readme, &section).unwrap();
        assert_eq!(
            spliced,
            format!("intro\n{README_BEGIN}\nnew\n{README_END}\noutro\n")
        );
        assert!(splice_readme("no markers", &section).is_err());
    }
}
