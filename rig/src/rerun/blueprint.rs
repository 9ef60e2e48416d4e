//! The default blueprint: the layout a recording opens in (3D scenes on
//! the left, the plots on the right). It travels with the recording, so
//! every viewer of a live run or of a saved `.rrd` sees the same views.

use rerun::blueprint::{
    Blueprint, ContainerLike, Grid, Horizontal, Spatial3DView, Tabs, TimeSeriesView, Vertical,
    Visualizer, VisualizerComponentMapping, components::VisualizerInstructionId,
};

use super::entity;
use super::series::{SERIES_ENTITY, series, series_component, series_names_component};

/// The default layout: the 3D scene(s) on the left; on the right attitude,
/// ESO, motors and disturbances (and with `timing` the processes' lateness
/// and execution), each a tab set of time-series views. With several
/// prefixes (`rig compare`), one 3D view per prefix and every plot overlays
/// all of them.
pub fn blueprint(prefixes: &[&str], timing: bool) -> Blueprint {
    // Each plot shows the series entity of every prefix, its line visualizer
    // reading the plot's component (and the lines' names) through a
    // component mapping: all series share one entity (see [`SERIES`]).
    let plot_all = |title: String, names: &[&str]| -> ContainerLike {
        let paths: Vec<String> = prefixes
            .iter()
            .map(|prefix| format!("/{}", entity(prefix, SERIES_ENTITY)))
            .collect();
        let mut view = TimeSeriesView::new(title)
            .with_origin("/")
            .with_contents(paths.iter().cloned());
        for path in paths {
            let entity_path = rerun::EntityPath::from(path.as_str());
            view = view.with_overrides(
                path,
                names.iter().map(|name| {
                    let mut visualizer = Visualizer::new("SeriesLines").with_mappings([
                        VisualizerComponentMapping::new_source_component(
                            rerun::Scalars::descriptor_scalars().component.as_str(),
                            series_component(name),
                        )
                        .into(),
                        VisualizerComponentMapping::new_source_component(
                            rerun::SeriesLines::descriptor_names().component.as_str(),
                            series_names_component(name),
                        )
                        .into(),
                    ]);
                    // The default line colours derive from this id: a
                    // random one (the default) recolours every recording.
                    let index = series(true)
                        .position(|(series_name, _)| series_name == name)
                        .unwrap_or(usize::MAX);
                    visualizer.id = VisualizerInstructionId::new_deterministic(&entity_path, index);
                    visualizer
                }),
            );
        }
        view.into()
    };
    let plot = |title: String, name: &str| plot_all(title, &[name]);
    let tabs = |views: Vec<ContainerLike>| -> ContainerLike { Tabs::new(views).into() };
    let attitude = if prefixes.len() > 1 {
        tabs(
            ["roll", "pitch", "yaw"]
                .iter()
                .map(|axis| plot(format!("{axis}, rad"), &format!("attitude_{axis}")))
                .collect(),
        )
    } else {
        plot_all(
            "attitude vs reference, rad".into(),
            &["attitude_roll", "attitude_pitch", "attitude_yaw"],
        )
    };
    let mut rows = vec![
        attitude,
        tabs(vec![
            plot("ESO z3: total disturbance, rad/s²".into(), "eso_z3"),
            plot("ESO z1: angle, rad".into(), "eso_z1"),
            plot("ESO z2: rate, rad/s".into(), "eso_z2"),
        ]),
        plot("motor command vs ESC, rad/s".into(), "motors"),
        tabs(vec![
            plot("wind, m/s".into(), "wind"),
            plot("force, N".into(), "force"),
            plot("torque, N·m".into(), "torque"),
        ]),
    ];
    if timing {
        rows.push(plot("process lateness and execution, µs".into(), "timing"));
    }
    let plots = Vertical::new(rows);
    let scenes: Vec<ContainerLike> = prefixes
        .iter()
        .map(|prefix| {
            let title = if prefix.is_empty() {
                "3D".to_string()
            } else {
                (*prefix).to_string()
            };
            Spatial3DView::new(title)
                .with_origin(format!("/{}", entity(prefix, "world")))
                .into()
        })
        .collect();
    let scene: ContainerLike = match scenes.len() {
        1 => scenes
            .into_iter()
            .next()
            .unwrap_or_else(|| Grid::new([]).into()),
        _ => Grid::new(scenes).with_grid_columns(2).into(),
    };
    Blueprint::new(Horizontal::new([scene, plots.into()]).with_column_shares([0.5, 0.5]))
}
