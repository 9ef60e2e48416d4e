//! The scalar series: their names, their lines' names and their components
//! in the `series` entity. The columns ([`TickColumns`](super::TickColumns)),
//! the scene's legend, the blueprint's plots, the recorder's thread and the
//! tests that read a recording back all take the series from here, so they
//! agree on the order and the names.

/// The scalar series, all in one entity (`series` under the recorder's
/// prefix): each a component `quadrig:NAME` holding one row per tick of
/// several values, one line each, named here in the order `push_scalars`
/// (`columns.rs`) fills (the names are the static component
/// `quadrig:NAME_names`). One entity rather than one per
/// plot: every entity's chunk repeats the row ids and both timelines, which
/// were half the recording's bytes; each plot of the blueprint picks its
/// component by a component mapping.
pub const SERIES: &[(&str, &[&str])] = &[
    ("attitude_roll", &["roll", "roll ref"]),
    ("attitude_pitch", &["pitch", "pitch ref"]),
    ("attitude_yaw", &["yaw", "yaw ref"]),
    ("eso_z1", &["z1 roll", "z1 pitch", "z1 yaw"]),
    ("eso_z2", &["z2 roll", "z2 pitch", "z2 yaw"]),
    ("eso_z3", &["z3 roll", "z3 pitch", "z3 yaw"]),
    (
        "motors",
        &[
            "motor 1 cmd",
            "motor 2 cmd",
            "motor 3 cmd",
            "motor 4 cmd",
            "motor 1 ESC",
            "motor 2 ESC",
            "motor 3 ESC",
            "motor 4 ESC",
        ],
    ),
    ("wind", &["wind x", "wind y", "wind z"]),
    ("force", &["force x", "force y", "force z"]),
    ("torque", &["torque x", "torque y", "torque z"]),
];

/// The entity of the scalar series ([`SERIES`]) under a recorder's prefix.
pub const SERIES_ENTITY: &str = "series";

/// Archetype name of the series' components: `quadrig:attitude_roll`…
pub const SERIES_ARCHETYPE: &str = "quadrig";

/// The component of series `name`, e.g. `quadrig:attitude_roll`.
pub fn series_component(name: &str) -> String {
    format!("{SERIES_ARCHETYPE}:{name}")
}

/// The static component naming the lines of series `name`.
pub fn series_names_component(name: &str) -> String {
    format!("{SERIES_ARCHETYPE}:{name}_names")
}

/// The descriptor of [`series_component`]`(name)`.
pub(super) fn series_descriptor(name: &str) -> rerun::ComponentDescriptor {
    let archetype = rerun::ArchetypeName::from_static_str(SERIES_ARCHETYPE);
    rerun::ComponentDescriptor {
        archetype: Some(archetype),
        component: rerun::ComponentIdentifier::from_archetype_field(archetype, name),
        component_type: None,
    }
}

/// Per-tick timing of each process, µs (multi-process runs only: `rig sim`
/// is one process without deadlines). Meaning as
/// [`rig_msgs::TickTiming`] and `timing.json`.
pub const TIMING_SERIES: &[(&str, &[&str])] = &[(
    "timing",
    &[
        "plant lateness",
        "disturbance lateness",
        "controller lateness",
        "ESC bridge lateness",
        "plant execution",
        "disturbance execution",
        "controller execution",
        "ESC bridge execution",
    ],
)];

/// The scalar series a recording carries: [`SERIES`], and with `timing`
/// [`TIMING_SERIES`] after them.
pub fn series(
    timing: bool,
) -> impl Iterator<Item = &'static (&'static str, &'static [&'static str])> {
    SERIES.iter().chain(
        TIMING_SERIES
            .iter()
            .take(if timing { TIMING_SERIES.len() } else { 0 }),
    )
}
