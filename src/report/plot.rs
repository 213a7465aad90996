//! SVG charts with plotters (SVG needs no font files, so reports render on any machine).

use std::path::Path;

use plotters::coord::ranged1d::ValueFormatter;
use plotters::prelude::*;

use crate::error::{Error, Result};

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

fn plot_err(e: impl std::fmt::Display) -> Error {
    Error::Invalid(format!("plotting: {e}"))
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi > lo {
        (lo, hi)
    } else {
        (lo - 0.5, hi + 0.5)
    }
}

/// A chart's mesh with its axis labels.
fn axes<'a, X, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>,
    x_label: &str,
    y_label: &str,
) -> Result<()>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()
        .map_err(plot_err)
}

/// A chart's legend of its labelled series.
fn legend<'a, X, Y>(chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>) -> Result<()>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(plot_err)
}

/// A series' points, (x, y).
pub type Points = Vec<(f64, f64)>;

/// Series named by owned strings, as [`lines`] and [`scatter`] take them.
pub fn named(series: &[(String, Vec<(f64, f64)>)]) -> Vec<(&str, Vec<(f64, f64)>)> {
    series
        .iter()
        .map(|(n, p)| (n.as_str(), p.clone()))
        .collect()
}

/// Line chart of several series; `log_y` for error curves. Written atomically.
pub fn lines(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    log_y: bool,
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (x0, x1) = range(series.iter().flat_map(|s| s.1.iter().map(|p| p.0)));
        let (y0, y1) = range(
            series
                .iter()
                .flat_map(|s| s.1.iter().map(|p| p.1))
                .filter(|v| !log_y || *v > 0.0),
        );
        let mut builder = chart_builder(&root, title, 20);
        if log_y {
            let mut chart = builder
                .build_cartesian_2d(x0..x1, (y0 * 0.8..y1 * 1.25).log_scale())
                .map_err(plot_err)?;
            draw_series(&mut chart, x_label, y_label, series, log_y)?;
        } else {
            let pad = 0.05 * (y1 - y0);
            let mut chart = builder
                .build_cartesian_2d(x0..x1, y0 - pad..y1 + pad)
                .map_err(plot_err)?;
            draw_series(&mut chart, x_label, y_label, series, log_y)?;
        }
        root.present().map_err(plot_err)?;
    }
    crate::io::write_atomic(path, svg.as_bytes())
}

fn draw_series<'a, X, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>,
    x_label: &str,
    y_label: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    log_y: bool,
) -> Result<()>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    axes(chart, x_label, y_label)?;
    for (k, (name, pts)) in series.iter().enumerate() {
        let c = COLOURS[k % COLOURS.len()];
        chart
            .draw_series(LineSeries::new(
                pts.iter().copied().filter(|p| !log_y || p.1 > 0.0),
                c.stroke_width(2),
            ))
            .map_err(plot_err)?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    legend(chart)
}

/// What every chart starts from: `title` in a `title_px` font, the margin and the axis label
/// areas.
fn chart_builder<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>,
    title: &str,
    title_px: u32,
) -> ChartBuilder<'a, 'b, SVGBackend<'b>> {
    let mut builder = ChartBuilder::on(root);
    builder
        .caption(title, ("sans-serif", title_px))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70);
    builder
}

/// Scatter of (truth, prediction) with the identity line: a regression plot.
pub fn regression(path: &Path, title: &str, axis_label: &str, pts: &[(f64, f64)]) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (600, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (lo, hi) = range(pts.iter().flat_map(|p| [p.0, p.1]));
        let pad = 0.03 * (hi - lo);
        let mut chart = chart_builder(&root, title, 18)
            .build_cartesian_2d(lo - pad..hi + pad, lo - pad..hi + pad)
            .map_err(plot_err)?;
        axes(
            &mut chart,
            &format!("target {axis_label}"),
            &format!("network {axis_label}"),
        )?;
        chart
            .draw_series(
                pts.iter()
                    .map(|&(x, y)| Circle::new((x, y), 2, COLOURS[0].mix(0.5).filled())),
            )
            .map_err(plot_err)?;
        chart
            .draw_series(LineSeries::new(
                [(lo, lo), (hi, hi)],
                COLOURS[1].stroke_width(1),
            ))
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    crate::io::write_atomic(path, svg.as_bytes())
}

/// Scatter of several point sets, with optional reference lines. Written atomically.
pub fn scatter(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    sets: &[(&str, Vec<(f64, f64)>)],
    lines: &[(&str, Vec<(f64, f64)>)],
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let all = || sets.iter().chain(lines).flat_map(|s| s.1.iter());
        let (x0, x1) = range(all().map(|p| p.0));
        let (y0, y1) = range(all().map(|p| p.1));
        let (px, py) = (0.03 * (x1 - x0), 0.03 * (y1 - y0));
        let mut chart = chart_builder(&root, title, 16)
            .build_cartesian_2d(x0 - px..x1 + px, y0 - py..y1 + py)
            .map_err(plot_err)?;
        axes(&mut chart, x_label, y_label)?;
        for (k, (name, pts)) in sets.iter().enumerate() {
            let c = COLOURS[k % COLOURS.len()];
            chart
                .draw_series(
                    pts.iter()
                        .map(move |&(x, y)| Circle::new((x, y), 2, c.mix(0.6).filled())),
                )
                .map_err(plot_err)?
                .label(*name)
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
        }
        for (k, (name, pts)) in lines.iter().enumerate() {
            let c = COLOURS[(sets.len() + k) % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(1)))
                .map_err(plot_err)?
                .label(*name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
        }
        legend(&mut chart)?;
        root.present().map_err(plot_err)?;
    }
    crate::io::write_atomic(path, svg.as_bytes())
}
