//! Per-tick costs: one plant step, one controller update, one full
//! in-process tick (plant → disturbance + controller → ESC → plant).
//!
//! `cargo bench -p rig --bench tick`

use std::hint::black_box;
use std::path::Path;

use controller_proc::{ControllerKind, FlightController};
use criterion::{Criterion, criterion_group, criterion_main};
use plant_proc::PlantNode;
use rig::Scenario;
use rig::sim::Simulation;
use rig_msgs::{Disturbance, EscFeedback, TICK_PERIOD_S};

fn scenario(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(format!("{name}.toml"));
    match Scenario::load(&path) {
        Ok(scenario) => scenario,
        Err(error) => panic!("{error}"),
    }
}

fn bench_plant(criterion: &mut Criterion) {
    let scenario = scenario("hover-waves");
    let mut plant = PlantNode::new(
        &scenario.vehicle,
        &scenario.initial,
        &scenario.sensors,
        1,
        1,
    )
    .unwrap();
    let hover = scenario.vehicle.hover_speed_rad_s();
    let mut disturbance = Disturbance {
        wind_world_m_s: [1.0, -0.5, 0.2],
        torque_body_n_m: [0.01, 0.0, 0.0],
        ..Default::default()
    };
    let mut feedback = EscFeedback {
        rotor_speed_rad_s: [hover + 1.0, hover - 1.0, hover, hover],
        ..Default::default()
    };
    criterion.bench_function("plant_step (publish + RK4 advance)", |bencher| {
        bencher.iter(|| {
            let state = plant.publish();
            disturbance.stamp = state.stamp;
            feedback.stamp = state.stamp;
            plant
                .advance(black_box(&disturbance), black_box(&feedback))
                .unwrap();
            black_box(state)
        })
    });
}

fn bench_controller(criterion: &mut Criterion) {
    let scenario = scenario("hover-pulse");
    for kind in [ControllerKind::Adrc, ControllerKind::Pid] {
        let mut simulation = Simulation::new(&scenario.with_controller(kind)).unwrap();
        let state = simulation.step().unwrap().plant;
        let mut controller = FlightController::new(
            &scenario.with_controller(kind).controller,
            &scenario.reference,
            &scenario.controller_model(),
            &state.truth,
            TICK_PERIOD_S,
        );
        let mut tick_state = state;
        criterion.bench_function(&format!("controller_update ({})", kind.name()), |bencher| {
            bencher.iter(|| {
                tick_state.stamp.tick += 1;
                black_box(controller.update_from_state(black_box(&tick_state)))
            })
        });
    }
}

fn bench_full_tick(criterion: &mut Criterion) {
    for (name, kind) in [
        ("hover-waves", ControllerKind::Adrc),
        ("hover-waves", ControllerKind::Pid),
        ("ship-deck", ControllerKind::Adrc),
    ] {
        let scenario = scenario(name).with_controller(kind);
        let fresh = Simulation::new(&scenario).unwrap();
        let mut simulation = fresh.clone();
        criterion.bench_function(&format!("full_tick ({name}, {})", kind.name()), |bencher| {
            bencher.iter(|| {
                if simulation.tick() >= simulation.ticks() {
                    simulation = fresh.clone();
                }
                black_box(simulation.step().unwrap())
            })
        });
    }
}

criterion_group!(benches, bench_plant, bench_controller, bench_full_tick);
criterion_main!(benches);
