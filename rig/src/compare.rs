//! `rig compare` and `rig report`: every attitude law on the same scenario
//! and seed, a markdown table and a figure; and, from all shipped
//! scenarios, the per-scenario results of `docs/results.md` and the
//! README's one-row-per-scenario summary.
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
use rig_scenario::{AttitudeAxis, Scenario};

/// Why a comparison failed.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    /// A controller's run failed.
    #[error("{controller}: {source}")]
    Run {
        /// The controller's name (`adrc`, `ladrc`, `pid`, `pid-weak`).
        controller: &'static str,
        /// Why its run failed.
        #[source]
        source: RunError,
    },
    /// Writing `comparison.md` or `comparison.png` failed.
    #[error("cannot write {path}: {message}")]
    Output {
        /// The file.
        path: PathBuf,
        /// The I/O or plotting error.
        message: String,
    },
    /// Recording a controller's run to Rerun failed.
    #[error("{controller}: {source}")]
    Rerun {
        /// The controller's name.
        controller: &'static str,
        /// The recorder's error.
        #[source]
        source: RecorderError,
    },
}

/// Results of one scenario under every controller.
pub struct Comparison {
    /// The scenario as given (each run swaps in its controller).
    pub scenario: Scenario,
    /// Each controller's result, in [`ControllerKind::ALL`] order.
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
    /// |Peak deviation| on the focus axis, ADRC over equal-bandwidth PID.
    pub peak_vs_pid: f64,
    /// RMS error on the focus axis, ADRC over equal-bandwidth PID.
    pub rms_vs_pid: f64,
    /// Position RMSE (norm of the three axes), ADRC over equal-bandwidth PID.
    pub position_vs_pid: f64,
    /// |Peak deviation| on the focus axis, ADRC over PD + weak I.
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

/// Markers around a generated section: the summary in the README and the
/// per-scenario tables in `docs/results.md` both sit between them, so the
/// hand-written text around each is kept when `rig report` rewrites it.
pub const RESULTS_BEGIN: &str =
    "<!-- results:begin (generated by `rig report`; do not edit by hand) -->";
/// The line that ends a generated section (see [`RESULTS_BEGIN`]).
pub const RESULTS_END: &str = "<!-- results:end -->";

/// Why a generated section cannot be put into a file's text.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SpliceError {
    /// The text does not contain `marker`.
    #[error("has no line `{marker}`")]
    MissingMarker {
        /// The missing marker ([`RESULTS_BEGIN`] or [`RESULTS_END`]).
        marker: &'static str,
    },
    /// The end marker comes before the begin marker.
    #[error("the line `{RESULTS_END}` comes before `{RESULTS_BEGIN}`")]
    MarkersOutOfOrder,
}

/// All `*.toml` files of a folder, sorted by name.
pub fn scenario_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|entry| entry.ok().map(|entry| entry.path()))
        .filter(|path| path.extension().is_some_and(|ext| ext == "toml"))
        .collect();
    files.sort();
    Ok(files)
}

/// The detailed results section (`docs/results.md`): the ratio table over
/// all scenarios, then each scenario's per-controller table and, with
/// `figures_dir` (a link relative to the page), its figure.
pub fn results_section(comparisons: &[Comparison], figures_dir: Option<&str>) -> String {
    let mut text = String::new();
    let _ = writeln!(text, "{RESULTS_BEGIN}");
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
    let _ = writeln!(text, "\n{RESULTS_END}");
    text
}

/// The PIDs ADRC is measured against; the summary takes the better of the
/// two on each score, so ADRC never looks good against a weak baseline only.
const BASELINES: [ControllerKind; 2] = [ControllerKind::Pid, ControllerKind::PidWeak];

/// One scenario's headline: ADRC against the best PID on the focus axis.
#[derive(Clone, Debug, PartialEq)]
pub struct Headline {
    /// ADRC's peak |error|, rad.
    pub adrc_peak_rad: f64,
    /// The PID with the smaller peak |error| and that peak, rad.
    pub best_pid_peak: (ControllerKind, f64),
    /// ADRC's recovery time, s (`None`: not recovered).
    pub adrc_recovery_s: Option<f64>,
    /// The PID that recovered first and its time, s (`None`: neither did).
    pub best_pid_recovery: Option<(ControllerKind, f64)>,
}

impl Comparison {
    /// ADRC against the best PID on the focus axis; `None` when a run is missing.
    pub fn headline(&self) -> Option<Headline> {
        let axis = self.scenario.metrics.focus_axis;
        let adrc = axis_metrics(self.metrics_of(ControllerKind::Adrc)?, axis);
        let mut baselines = Vec::with_capacity(BASELINES.len());
        for kind in BASELINES {
            baselines.push((kind, axis_metrics(self.metrics_of(kind)?, axis)));
        }
        let best_pid_peak = baselines
            .iter()
            .map(|(kind, metrics)| (*kind, metrics.peak_deviation_rad.abs()))
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        let best_pid_recovery = baselines
            .iter()
            .filter_map(|(kind, metrics)| metrics.recovery_time_s.map(|s| (*kind, s)))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        Some(Headline {
            adrc_peak_rad: adrc.peak_deviation_rad.abs(),
            best_pid_peak,
            adrc_recovery_s: adrc.recovery_time_s,
            best_pid_recovery,
        })
    }

    /// Who touched the ground or the deck: in a landing scenario the range
    /// of touchdown speeds, otherwise each crash with its time.
    fn touchdown_note(&self) -> String {
        let touchdowns: Vec<(ControllerKind, &crate::metrics::Touchdown)> = self
            .runs
            .iter()
            .filter_map(|(kind, result)| result.metrics.touchdown.as_ref().map(|t| (*kind, t)))
            .collect();
        if touchdowns.is_empty() {
            return String::new();
        }
        if self.scenario.reference.needs_deck() {
            let speeds = touchdowns.iter().map(|(_, t)| t.relative_vz_m_s);
            let lowest = speeds.clone().fold(f64::INFINITY, f64::min);
            let highest = speeds.fold(f64::NEG_INFINITY, f64::max);
            format!(
                "{} of {} land at {lowest:.3} to {highest:.3} m/s",
                touchdowns.len(),
                self.runs.len()
            )
        } else {
            let crashes: Vec<String> = touchdowns
                .iter()
                .map(|(kind, t)| format!("{} at {:.3} s", kind.name(), t.time_s))
                .collect();
            format!("crashed: {}", crashes.join(", "))
        }
    }
}

/// The README's summary section: one row per scenario, ADRC against the
/// better of the two PIDs on the focus axis (peak error and recovery, the
/// scores a disturbance-rejection claim rests on), and a link to the
/// detailed tables (`details_link`, relative to the README).
pub fn summary_section(comparisons: &[Comparison], details_link: &str) -> String {
    let mut text = String::new();
    let _ = writeln!(text, "{RESULTS_BEGIN}");
    let _ = writeln!(
        text,
        "\n| scenario | axis | peak ADRC [°] | peak best PID [°] | ADRC/PID | \
         recovery ADRC [s] | recovery best PID [s] | note |"
    );
    let _ = writeln!(text, "|---|---|---:|---:|---:|---:|---:|---|");
    for comparison in comparisons {
        let Some(headline) = comparison.headline() else {
            continue;
        };
        let (peak_kind, peak_pid) = headline.best_pid_peak;
        let ratio = if peak_pid > 0.0 {
            headline.adrc_peak_rad / peak_pid
        } else {
            f64::NAN
        };
        let pid_recovery = headline.best_pid_recovery.map_or_else(
            || recovery(None),
            |(kind, seconds)| format!("{} `{}`", recovery(Some(seconds)), kind.name()),
        );
        let _ = writeln!(
            text,
            "| `{}` | {} | {:.4} | {:.4} `{}` | {ratio:.3} ({}) | {} | {pid_recovery} | {} |",
            comparison.scenario.scenario.name,
            comparison.scenario.metrics.focus_axis.name(),
            headline.adrc_peak_rad.to_degrees(),
            peak_pid.to_degrees(),
            peak_kind.name(),
            verdict(ratio),
            recovery(headline.adrc_recovery_s),
            comparison.touchdown_note(),
        );
    }
    let _ = writeln!(
        text,
        "\nEvery controller's scores, the ratios against each PID and the figures: \
         [{details_link}]({details_link})."
    );
    let _ = writeln!(text, "\n{RESULTS_END}");
    text
}

/// Where the generated section of `text` starts and where it ends (just
/// past the end marker).
fn section_bounds(text: &str) -> Result<(usize, usize), SpliceError> {
    let begin = text.find(RESULTS_BEGIN).ok_or(SpliceError::MissingMarker {
        marker: RESULTS_BEGIN,
    })?;
    let end = text.find(RESULTS_END).ok_or(SpliceError::MissingMarker {
        marker: RESULTS_END,
    })?;
    if end < begin {
        return Err(SpliceError::MarkersOutOfOrder);
    }
    Ok((begin, end + RESULTS_END.len()))
}

/// Checks that `text` has a generated section to replace, so `rig report`
/// can refuse a file before it spends a minute on the comparisons.
pub fn check_section(text: &str) -> Result<(), SpliceError> {
    section_bounds(text).map(|_| ())
}

/// Replaces the generated section of `text` (markers included) with
/// `section`, which carries its own markers.
pub fn splice_section(text: &str, section: &str) -> Result<String, SpliceError> {
    let (begin, end) = section_bounds(text)?;
    Ok(format!(
        "{}{}{}",
        &text[..begin],
        section.trim_end(),
        &text[end..]
    ))
}

/// A Markdown link to `target` from a page in `from_dir`, both absolute
/// and canonical (symbolic links and `..` resolved), e.g. `../results`
/// from `docs/` to the figures.
pub fn relative_link(from_dir: &Path, target: &Path) -> String {
    let from: Vec<_> = from_dir.components().collect();
    let to: Vec<_> = target.components().collect();
    let common = from.iter().zip(&to).take_while(|(a, b)| a == b).count();
    let ups = std::iter::repeat_n("..".to_string(), from.len() - common);
    let downs = to[common..]
        .iter()
        .map(|part| part.as_os_str().to_string_lossy().into_owned());
    let parts: Vec<String> = ups.chain(downs).collect();
    if parts.is_empty() {
        ".".to_string()
    } else {
        parts.join("/")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splice_replaces_only_the_marked_section() {
        let text = format!("intro\n{RESULTS_BEGIN}\nold\n{RESULTS_END}\noutro\n");
        let section = format!("{RESULTS_BEGIN}\nnew\n{RESULTS_END}\n");
        let spliced = splice_section(&text, &section).unwrap();
        assert_eq!(
            spliced,
            format!("intro\n{RESULTS_BEGIN}\nnew\n{RESULTS_END}\noutro\n")
        );
        assert_eq!(check_section(&text), Ok(()));
        assert_eq!(
            splice_section("no markers", &section),
            Err(SpliceError::MissingMarker {
                marker: RESULTS_BEGIN
            })
        );
        assert_eq!(
            splice_section(&format!("{RESULTS_BEGIN}\n"), &section),
            Err(SpliceError::MissingMarker {
                marker: RESULTS_END
            })
        );
        assert_eq!(
            check_section(&format!("{RESULTS_END}\n{RESULTS_BEGIN}\n")),
            Err(SpliceError::MarkersOutOfOrder)
        );
    }

    #[test]
    fn links_are_relative_to_the_page() {
        let root = Path::new("/repo");
        assert_eq!(
            relative_link(&root.join("docs"), &root.join("results")),
            "../results"
        );
        assert_eq!(
            relative_link(root, &root.join("docs/results.md")),
            "docs/results.md"
        );
        assert_eq!(relative_link(root, &root.join("results")), "results");
        assert_eq!(relative_link(root, root), ".");
        assert_eq!(
            relative_link(Path::new("/a/b/c"), Path::new("/a/x")),
            "../../x"
        );
    }
}
