//! Line charts as PNG files, for the figures in the docs and the demo's report.
//!
//! Text needs a font: DejaVu Sans from the system (Debian's fonts-dejavu-core) is
//! registered when present; without it the chart is drawn without its labels rather
//! than not at all.

use std::path::Path;

use plotters::prelude::*;

/// One curve: a name and its (x, y) points.
pub struct Series<'a> {
    /// Legend text.
    pub name: &'a str,
    /// The points.
    pub points: Vec<(f64, f64)>,
}

const FONT_PATHS: [&str; 2] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers the system font once; false when none was found.
fn font() -> bool {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *REGISTERED.get_or_init(|| {
        FONT_PATHS.iter().any(|path| {
            std::fs::read(path)
                .ok()
                .map(|bytes| {
                    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
                })
                .unwrap_or(false)
        })
    })
}

/// Draws `series` (stacked panels, one per entry of `panels`) to a PNG at `path`.
/// Each panel: a y-axis label and its curves; all share the x axis.
pub fn panels(
    path: &Path,
    title: &str,
    x_label: &str,
    panels: &[(&str, Vec<Series>)],
) -> Result<(), String> {
    let labels = font();
    let root =
        BitMapBackend::new(path, (1000, 300 * panels.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let root = if labels {
        root.titled(title, ("sans-serif", 22))
            .map_err(|e| e.to_string())?
    } else {
        root
    };
    let colours = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(140, 86, 75),
    ];
    for (area, (y_label, series)) in root
        .split_evenly((panels.len().max(1), 1))
        .iter()
        .zip(panels)
    {
        let all = series.iter().flat_map(|s| s.points.iter());
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for &(x, y) in all.filter(|(x, y)| x.is_finite() && y.is_finite()) {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
        // No finite points (or a single value): a unit range instead of an empty one.
        if x0 >= x1 {
            (x0, x1) = (0.0, 1.0);
        }
        if y0 >= y1 {
            (y0, y1) = (y0.min(0.0) - 1.0, y1.max(0.0) + 1.0);
        }
        let pad = (y1 - y0) * 0.05;
        let mut chart = ChartBuilder::on(area);
        chart.margin(10);
        if labels {
            chart.x_label_area_size(35).y_label_area_size(60);
        }
        let mut chart = chart
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
            .map_err(|e| e.to_string())?;
        if labels {
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(*y_label)
                .draw()
                .map_err(|e| e.to_string())?;
        } else {
            chart
                .configure_mesh()
                .disable_x_mesh()
                .disable_y_mesh()
                .draw()
                .map_err(|e| e.to_string())?;
        }
        for (k, s) in series.iter().enumerate() {
            let colour = colours[k % colours.len()];
            let line = chart
                .draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    colour.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?;
            if labels {
                line.label(s.name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
            }
        }
        if labels {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| e.to_string())?;
        }
    }
    root.present().map_err(|e| e.to_string())
}
