//! The static part of the scene, logged once per recorder before its
//! first tick: the vehicle's drawn geometry (body, arms, rotor discs by
//! spin direction, nose), the deck plate, the trajectory lines' colours and
//! the wind arrow's origin, and the names of every series' lines (under a
//! prefix, each name says whose it is).

use plant_proc::VehicleParams;
use rig_msgs::geometry::{ROTOR_POSITION_SIGN, SPIN_DIRECTION};

use super::entity;
use super::error::RecorderError;
use super::series::{SERIES_ARCHETYPE, SERIES_ENTITY, series};

/// Where the wind arrow starts, body frame, m: above the vehicle, clear of
/// the rotor discs.
const WIND_ARROW_ORIGIN_BODY_M: [f32; 3] = [0.0, 0.0, 0.3];

/// The static part of the scene, logged once.
pub(super) fn log_static_scene(
    stream: &rerun::RecordingStream,
    prefix: &str,
    vehicle: &VehicleParams,
    timing: bool,
) -> Result<(), RecorderError> {
    // Under a prefix (`rig compare`: one per controller, every plot
    // overlaying all of them) each line says whose it is.
    let line_name = |line: &str| {
        if prefix.is_empty() {
            line.to_string()
        } else {
            format!("{prefix} {line}")
        }
    };
    let mut line_names = rerun::DynamicArchetype::new(SERIES_ARCHETYPE);
    for (name, names) in series(timing) {
        let field = rerun::ComponentIdentifier::try_new(format!("{name}_names"))?;
        line_names = line_names.with_component::<rerun::components::Name>(
            field,
            names.iter().map(|line| line_name(line)),
        );
    }
    stream.log_static(entity(prefix, SERIES_ENTITY), &line_names)?;
    let offset_m = vehicle.rotor_offset_m() as f32;
    let rotor_centres: Vec<[f32; 3]> = ROTOR_POSITION_SIGN
        .iter()
        .map(|(x, y)| [*x as f32 * offset_m, *y as f32 * offset_m, 0.0])
        .collect();
    // A drawn size, not a model parameter: 60 % of the rotor offset keeps
    // neighbouring discs (2 × offset apart) from touching.
    let rotor_radius_m = 0.6 * offset_m;
    let circle = |centre: [f32; 3]| -> Vec<[f32; 3]> {
        (0..=32)
            .map(|step| {
                let angle = step as f32 / 32.0 * std::f32::consts::TAU;
                [
                    centre[0] + rotor_radius_m * angle.cos(),
                    centre[1] + rotor_radius_m * angle.sin(),
                    centre[2] + 0.01,
                ]
            })
            .collect()
    };
    let vehicle_path = entity(prefix, "world/vehicle");
    stream.log_static(
        format!("{vehicle_path}/body"),
        &rerun::Boxes3D::from_half_sizes([(0.4 * offset_m, 0.4 * offset_m, 0.03)])
            .with_colors([[90, 90, 100]])
            .with_fill_mode(rerun::FillMode::Solid),
    )?;
    stream.log_static(
        format!("{vehicle_path}/arms"),
        &rerun::LineStrips3D::new([
            [rotor_centres[0], rotor_centres[1]],
            [rotor_centres[2], rotor_centres[3]],
        ])
        .with_colors([[60, 60, 60]])
        .with_radii([0.008]),
    )?;
    for (direction, name, color) in [(1.0, "ccw", [40, 160, 255]), (-1.0, "cw", [255, 140, 30])] {
        let discs: Vec<Vec<[f32; 3]>> = rotor_centres
            .iter()
            .zip(SPIN_DIRECTION)
            .filter(|(_, spin)| *spin == direction)
            .map(|(centre, _)| circle(*centre))
            .collect();
        stream.log_static(
            format!("{vehicle_path}/rotors/{name}"),
            &rerun::LineStrips3D::new(discs)
                .with_colors([color])
                .with_radii([0.004]),
        )?;
    }
    // Body +x (forward): the nose.
    stream.log_static(
        format!("{vehicle_path}/nose"),
        &rerun::Arrows3D::from_vectors([[1.5 * offset_m, 0.0, 0.0]]).with_colors([[220, 40, 40]]),
    )?;
    // A drawn deck plate (3 m × 3 m), its top at the deck frame's origin
    // (the touchdown point).
    stream.log_static(
        entity(prefix, "world/deck/plate"),
        &rerun::Boxes3D::from_centers_and_half_sizes([(0.0, 0.0, -0.025)], [(1.5, 1.5, 0.025)])
            .with_colors([[120, 130, 120]])
            .with_fill_mode(rerun::FillMode::Solid),
    )?;
    for (path, color, radius_m) in [
        ("world/trajectory/actual", [40, 200, 80], 0.01),
        ("world/trajectory/reference", [200, 200, 200], 0.006),
    ] {
        stream.log_static(
            entity(prefix, path),
            &rerun::LineStrips3D::update_fields()
                .with_colors([color])
                .with_radii([radius_m]),
        )?;
    }
    stream.log_static(
        vehicle_path.as_str(),
        &rerun::Arrows3D::update_fields()
            .with_origins([WIND_ARROW_ORIGIN_BODY_M])
            .with_colors([[120, 180, 255]]),
    )?;
    Ok(())
}
