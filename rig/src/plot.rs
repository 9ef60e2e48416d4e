//! The comparison figure: attitude responses and trajectories of every
//! controller on one scenario (the paper's Figs. 6–8, side by side).
//!
//! Fonts are embedded (DejaVu Sans from the `dejavu` crate) so figures render
//! the same on a bare CI machine as on a desktop.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

use crate::run::TraceSample;

/// One controller's trace and its plot colour.
pub struct Series<'a> {
    /// Legend label (the controller's name).
    pub label: &'a str,
    /// The trace to plot; its colour follows its position in the slice.
    pub trace: &'a [TraceSample],
}

const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(23, 190, 207),
    RGBColor(214, 39, 40),
    RGBColor(255, 127, 14),
];

fn register_font() -> Result<(), String> {
    static REGISTER: Once = Once::new();
    let mut result = Ok(());
    REGISTER.call_once(|| {
        result = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        )
        .map_err(|_| "embedded DejaVu Sans font rejected by plotters".to_string());
    });
    result
}

/// Data range plus 8 % margins, at least `min_span` wide so a quiet signal
/// shows as a flat line instead of magnified rounding noise.
fn padded_range(values: impl Iterator<Item = f64>, min_span: f64) -> std::ops::Range<f64> {
    let (low, high) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(low, high), value| {
        (low.min(value), high.max(value))
    });
    if !low.is_finite() || !high.is_finite() {
        return -1.0..1.0;
    }
    let centre = 0.5 * (low + high);
    let half = 0.5 * (high - low).max(min_span) * 1.08;
    (centre - half)..(centre + half)
}

type Extract = fn(&TraceSample) -> f64;

struct Panel {
    caption: &'static str,
    y_label: &'static str,
    actual: Extract,
    reference: Option<Extract>,
    /// Smallest y span shown, in the panel's units.
    min_span: f64,
}

fn draw_time_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
    series: &[Series<'_>],
) -> Result<(), String> {
    let t_end = series
        .iter()
        .filter_map(|s| s.trace.last().map(|sample| sample.t_s))
        .fold(0.0, f64::max);
    let values = series.iter().flat_map(|s| {
        s.trace.iter().flat_map(move |sample| {
            std::iter::once((panel.actual)(sample))
                .chain(panel.reference.map(|reference| reference(sample)))
        })
    });
    let y_range = padded_range(values, panel.min_span);
    let mut chart = ChartBuilder::on(area)
        .caption(panel.caption, ("sans-serif", 19))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_end.max(1e-3), y_range)
        .map_err(|error| error.to_string())?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc(panel.y_label)
        .label_style(("sans-serif", 15))
        .max_light_lines(1)
        .draw()
        .map_err(|error| error.to_string())?;
    if let (Some(reference), Some(first)) = (panel.reference, series.first()) {
        chart
            .draw_series(LineSeries::new(
                first.trace.iter().map(|s| (s.t_s, reference(s))),
                BLACK.stroke_width(1),
            ))
            .map_err(|error| error.to_string())?
            .label("reference")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    }
    for (index, line) in series.iter().enumerate() {
        let color = COLORS[index % COLORS.len()];
        chart
            .draw_series(LineSeries::new(
                line.trace.iter().map(|s| (s.t_s, (panel.actual)(s))),
                color.stroke_width(2),
            ))
            .map_err(|error| error.to_string())?
            .label(line.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(|error| error.to_string())
}

fn draw_top_view<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    series: &[Series<'_>],
) -> Result<(), String> {
    let xs = series.iter().flat_map(|s| {
        s.trace
            .iter()
            .flat_map(|p| [p.position_world_m[0], p.position_ref_world_m[0]])
    });
    let ys = series.iter().flat_map(|s| {
        s.trace
            .iter()
            .flat_map(|p| [p.position_world_m[1], p.position_ref_world_m[1]])
    });
    let (x_range, y_range) = (padded_range(xs, 0.05), padded_range(ys, 0.05));
    let mut chart = ChartBuilder::on(area)
        .caption("trajectory, top view", ("sans-serif", 19))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(70)
        .build_cartesian_2d(x_range, y_range)
        .map_err(|error| error.to_string())?;
    chart
        .configure_mesh()
        .x_desc("x [m]")
        .y_desc("y [m]")
        .label_style(("sans-serif", 15))
        .max_light_lines(1)
        .draw()
        .map_err(|error| error.to_string())?;
    if let Some(first) = series.first() {
        chart
            .draw_series(LineSeries::new(
                first
                    .trace
                    .iter()
                    .map(|p| (p.position_ref_world_m[0], p.position_ref_world_m[1])),
                BLACK.stroke_width(1),
            ))
            .map_err(|error| error.to_string())?;
    }
    for (index, line) in series.iter().enumerate() {
        let color = COLORS[index % COLORS.len()];
        chart
            .draw_series(LineSeries::new(
                line.trace
                    .iter()
                    .map(|p| (p.position_world_m[0], p.position_world_m[1])),
                color.stroke_width(2),
            ))
            .map_err(|error| error.to_string())?;
    }
    Ok(())
}

/// Writes the comparison PNG.
pub fn comparison_figure(path: &Path, title: &str, series: &[Series<'_>]) -> Result<(), String> {
    register_font()?;
    let root = BitMapBackend::new(path, (1500, 920)).into_drawing_area();
    root.fill(&WHITE).map_err(|error| error.to_string())?;
    let root = root
        .titled(title, ("sans-serif", 26))
        .map_err(|error| error.to_string())?;
    let areas = root.split_evenly((2, 3));
    let panels = [
        Panel {
            caption: "roll",
            y_label: "roll [deg]",
            actual: |s| s.attitude_rpy_rad[0].to_degrees(),
            reference: Some(|s| s.attitude_ref_rpy_rad[0].to_degrees()),
            min_span: 0.05,
        },
        Panel {
            caption: "pitch",
            y_label: "pitch [deg]",
            actual: |s| s.attitude_rpy_rad[1].to_degrees(),
            reference: Some(|s| s.attitude_ref_rpy_rad[1].to_degrees()),
            min_span: 0.05,
        },
        Panel {
            caption: "yaw",
            y_label: "yaw [deg]",
            actual: |s| s.attitude_rpy_rad[2].to_degrees(),
            reference: Some(|s| s.attitude_ref_rpy_rad[2].to_degrees()),
            min_span: 0.05,
        },
        Panel {
            caption: "altitude",
            y_label: "z [m]",
            actual: |s| s.position_world_m[2],
            reference: Some(|s| s.position_ref_world_m[2]),
            min_span: 0.01,
        },
        Panel {
            caption: "position error |p_ref − p|",
            y_label: "error [m]",
            actual: |s| {
                let [x, y, z] = std::array::from_fn::<f64, 3, _>(|i| {
                    s.position_ref_world_m[i] - s.position_world_m[i]
                });
                x.hypot(y).hypot(z)
            },
            reference: None,
            min_span: 0.01,
        },
    ];
    for (area, panel) in areas.iter().zip(&panels) {
        draw_time_panel(area, panel, series)?;
    }
    draw_top_view(&areas[5], series)?;
    root.present()
        .map_err(|error| format!("cannot write {}: {error}", path.display()))
}
