//! Closed-loop behaviour of the whole in-process rig, checked by invariants
//! rather than recorded numbers.

use std::path::Path;

use controller_proc::ControllerKind;
use rig::Scenario;
use rig::compare::{compare, results_section, scenario_files, summary_section};
use rig::run::{RunOptions, run};
use rig::sim::Simulation;
use rig_tests::{scenario_path, workspace_root};

fn scenario(text: &str) -> Scenario {
    Scenario::parse(text, Path::new("inline.toml")).expect("valid inline scenario")
}

const CALM_HOVER: &str = r#"
[scenario]
name = "calm"
duration_s = 10.0
seed = 1
[reference]
kind = "hover"
position_world_m = [0.0, 0.0, 5.0]
"#;

#[test]
fn calm_hover_holds_position_with_every_controller() {
    for kind in ControllerKind::ALL {
        let mut simulation = Simulation::new(&scenario(CALM_HOVER).with_controller(kind)).unwrap();
        let mut worst_m: f64 = 0.0;
        for _ in 0..simulation.ticks() {
            let record = simulation.step().unwrap();
            let [x, y, z] = record.plant.truth.position_world_m;
            worst_m = worst_m.max(x.hypot(y).hypot(z - 5.0));
        }
        // Starting exactly in trim, nothing may push the vehicle away.
        assert!(worst_m < 1e-3, "{}: drifted {worst_m} m", kind.name());
    }
}

#[test]
fn position_step_settles_with_every_controller() {
    let text = r#"
[scenario]
name = "step"
duration_s = 12.0
seed = 1
[reference]
kind = "steps"
steps = [
  { at_s = 0.0, position_world_m = [0.0, 0.0, 5.0] },
  { at_s = 1.0, position_world_m = [1.0, -1.0, 6.0], yaw_rad = 0.5 },
]
"#;
    for kind in ControllerKind::ALL {
        let mut simulation = Simulation::new(&scenario(text).with_controller(kind)).unwrap();
        let mut last = None;
        for _ in 0..simulation.ticks() {
            last = Some(simulation.step().unwrap());
        }
        let state = last.unwrap().plant.truth;
        let [x, y, z] = state.position_world_m;
        let error = (x - 1.0).hypot(y + 1.0).hypot(z - 6.0);
        assert!(
            error < 0.02,
            "{}: {error} m from the set-point after 11 s",
            kind.name()
        );
        assert!(
            (state.euler_rpy_rad[2] - 0.5).abs() < 0.01,
            "{}: yaw {}",
            kind.name(),
            state.euler_rpy_rad[2]
        );
    }
}

#[test]
fn eso_estimates_a_constant_torque_disturbance() {
    // hover-step: 0.05 N·m roll torque from 2 s. In steady state the roll
    // ESO's z3 must equal the disturbance acceleration τ/Ixx (drag and
    // coupling vanish at rest).
    let mut simulation =
        Simulation::new(&Scenario::load(&scenario_path("hover-step")).unwrap()).unwrap();
    let mut last = None;
    for _ in 0..simulation.ticks() {
        last = Some(simulation.step().unwrap());
    }
    let z3 = last.unwrap().command.debug.eso_z3_rad_s2[0];
    let expected = 0.05 / 0.017;
    assert!(
        (z3 - expected).abs() < 0.01 * expected,
        "z3 {z3}, expected {expected}"
    );
}

#[test]
fn every_shipped_scenario_loads_and_compares() {
    let files = scenario_files(&workspace_root().join("scenarios")).unwrap();
    assert!(
        files.len() >= 7,
        "expected the seven required scenarios and more, found {}",
        files.len()
    );
    for required in [
        "hover-pulse",
        "hover-step",
        "hover-sine",
        "hover-waves",
        "gust-1cos",
        "helix",
        "ship-deck",
    ] {
        assert!(
            files
                .iter()
                .any(|file| file.ends_with(format!("{required}.toml"))),
            "missing {required}"
        );
    }
    for file in &files {
        let scenario = Scenario::load(file).unwrap();
        let comparison = compare(&scenario, None, None).unwrap();
        assert_eq!(comparison.runs.len(), ControllerKind::ALL.len());
        for (kind, result) in &comparison.runs {
            let metrics = &result.metrics;
            assert_eq!(
                metrics.ticks,
                scenario.ticks(),
                "{}: {}",
                file.display(),
                kind.name()
            );
            assert!(metrics.roll.rms_rad.is_finite() && metrics.x.rmse_m.is_finite());
        }
    }
}

#[test]
fn ship_deck_landing_touches_down_gently() {
    let scenario = Scenario::load(&scenario_path("ship-deck")).unwrap();
    for kind in ControllerKind::ALL {
        let result = run(&scenario.with_controller(kind), RunOptions::default()).unwrap();
        let touchdown = result.metrics.touchdown.expect("the vehicle lands");
        // Recovery limit for a deck landing: well under 1 m/s relative.
        assert!(
            touchdown.relative_vz_m_s > -1.0 && touchdown.relative_vz_m_s < 0.0,
            "{}: {:?}",
            kind.name(),
            touchdown
        );
    }
}

#[test]
fn readme_and_results_page_are_what_rig_report_generates() {
    // The README's summary and docs/results.md must be regenerated (`rig
    // report`) whenever a scenario or the code changes what the rig
    // computes. The links are the ones `rig report` writes with its default
    // paths: README.md → docs/results.md, docs/results.md → results/.
    let root = workspace_root();
    let mut comparisons = Vec::new();
    for file in scenario_files(&root.join("scenarios")).unwrap() {
        comparisons.push(compare(&Scenario::load(&file).unwrap(), None, None).unwrap());
    }
    let stale = "stale: run `cargo run --release -p rig -- report`";
    let details = results_section(&comparisons, Some("../results"));
    let page = std::fs::read_to_string(root.join("docs/results.md")).unwrap();
    assert!(
        page.contains(details.trim_end()),
        "docs/results.md is {stale}"
    );
    let summary = summary_section(&comparisons, "docs/results.md");
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    assert!(readme.contains(summary.trim_end()), "README.md is {stale}");
    // One summary row per scenario, each naming its scenario.
    for comparison in &comparisons {
        let row = format!("| `{}` |", comparison.scenario.scenario.name);
        assert!(summary.contains(&row), "no row {row} in {summary}");
    }
}

#[test]
fn adrc_beats_the_equal_bandwidth_pid_on_every_torque_disturbance_it_observes() {
    // The headline claim, from fresh runs rather than the README's table:
    // on every shipped scenario with a torque disturbance and the observer
    // fed the measured torque, ADRC's peak and RMS attitude errors on the
    // focus axis are below the equal-bandwidth PID's. (Fed only the
    // commanded torque with a 2× wrong b0, it is not: that scenario shows
    // the failure, and is left out.)
    use disturbance_proc::config::Channel;
    let root = workspace_root();
    let mut checked = Vec::new();
    for file in scenario_files(&root.join("scenarios")).unwrap() {
        let scenario = Scenario::load(&file).unwrap();
        let torque = scenario.disturbance.events.iter().any(|event| {
            matches!(
                event.channel(),
                Channel::TorqueX | Channel::TorqueY | Channel::TorqueZ
            )
        });
        let observed = scenario.controller.adrc.observer_input
            == controller_proc::config::ObserverInput::EscFeedback;
        if !(torque && observed) {
            continue;
        }
        let comparison = compare(&scenario, None, None).unwrap();
        let ratios = comparison.ratios().unwrap();
        let name = &scenario.scenario.name;
        assert!(
            ratios.peak_vs_pid < 1.0 && ratios.rms_vs_pid < 1.0,
            "{name}: ADRC/PID peak {:.3}, RMS {:.3}",
            ratios.peak_vs_pid,
            ratios.rms_vs_pid
        );
        checked.push(name.clone());
    }
    checked.sort();
    assert_eq!(
        checked,
        [
            "hover-pulse",
            "hover-pulse-inertia-minus50",
            "hover-pulse-inertia-plus50",
            "hover-sine",
            "hover-step",
            "hover-waves"
        ],
        "the torque-disturbance scenarios"
    );
}
