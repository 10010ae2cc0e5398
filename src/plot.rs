//! SVG plots (plotters): heatmaps of errors over the envelope, time histories.

use crate::grid::Grid2;
use plotters::prelude::*;

/// What can go wrong drawing a plot.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlotError {
    /// The drawing backend failed.
    #[error("{0}")]
    Drawing(String),
    /// A heatmap panel's values do not cover its grid.
    #[error("heatmap panel `{panel}`: {values} values for a grid of {nodes} nodes")]
    PanelSize {
        /// The panel's title.
        panel: String,
        /// Values given.
        values: usize,
        /// Nodes of the grid.
        nodes: usize,
    },
}

fn drawing(e: impl std::fmt::Display) -> PlotError {
    PlotError::Drawing(e.to_string())
}

/// One heatmap panel: a title and values over a grid (x-major), already in display units.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// Panel title, units included.
    pub title: String,
    /// Values over the grid, x-major.
    pub values: &'a [f64],
}

/// A diverging colour for `v` in `[-m, m]`: blue below zero, white at zero, red above.
fn diverging(v: f64, m: f64) -> RGBColor {
    let t = if m > 0.0 {
        (v / m).clamp(-1.0, 1.0)
    } else {
        0.0
    };
    let fade = |c: f64| (255.0 * (1.0 - t.abs()) + c * t.abs()) as u8;
    if t >= 0.0 {
        RGBColor(fade(200.0), fade(30.0), fade(30.0))
    } else {
        RGBColor(fade(30.0), fade(60.0), fade(200.0))
    }
}

/// Draws heatmap panels, `cols` to a row, over a grid whose axes are in degrees.
/// Each panel has its own symmetric colour scale, printed in its title.
///
/// ```
/// use dockcal::grid::Grid2;
/// use dockcal::plot::{heatmaps_svg, Panel};
/// let g = Grid2::new(vec![0.0, 1.0], vec![0.0, 1.0]).unwrap();
/// let v = [0.0, 1.0, -1.0, 0.5];
/// let svg = heatmaps_svg("test", "psi (deg)", "theta (deg)", &g, &[Panel { title: "x (arcsec)".into(), values: &v }], 3).unwrap();
/// assert!(svg.starts_with("<svg"));
/// // Values that do not cover the grid are an error, not a panic.
/// let short = heatmaps_svg("test", "x", "y", &g, &[Panel { title: "x".into(), values: &v[..3] }], 3);
/// assert!(matches!(short, Err(dockcal::plot::PlotError::PanelSize { values: 3, nodes: 4, .. })));
/// ```
pub fn heatmaps_svg(
    title: &str,
    x_label: &str,
    y_label: &str,
    grid_deg: &Grid2,
    panels: &[Panel<'_>],
    cols: usize,
) -> Result<String, PlotError> {
    if let Some(p) = panels.iter().find(|p| p.values.len() != grid_deg.len()) {
        return Err(PlotError::PanelSize {
            panel: p.title.clone(),
            values: p.values.len(),
            nodes: grid_deg.len(),
        });
    }
    let mut svg = String::new();
    let cols = cols.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(cols).max(1);
    let (w, h) = (420 * cols as u32, 420 * rows as u32 + 40);
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(drawing)?;
        let root = root.titled(title, ("sans-serif", 18)).map_err(drawing)?;
        let areas = root.split_evenly((rows, cols));
        let (xs, ys) = (&grid_deg.xs(), &grid_deg.ys());
        let half = |a: &[f64], i: usize| {
            let lo = if i == 0 {
                a[0]
            } else {
                0.5 * (a[i - 1] + a[i])
            };
            let hi = if i + 1 == a.len() {
                a[i]
            } else {
                0.5 * (a[i] + a[i + 1])
            };
            (lo, hi)
        };
        for (area, p) in areas.iter().zip(panels) {
            let m = p.values.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            let caption = if m >= 0.01 || m == 0.0 {
                format!("{}  [±{m:.3}]", p.title)
            } else {
                format!("{}  [±{m:.2e}]", p.title)
            };
            let mut chart = ChartBuilder::on(area)
                .caption(caption, ("sans-serif", 14))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(45)
                .build_cartesian_2d(xs[0]..xs[xs.len() - 1], ys[0]..ys[ys.len() - 1])
                .map_err(drawing)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc(x_label)
                .y_desc(y_label)
                .draw()
                .map_err(drawing)?;
            let cells = (0..xs.len()).flat_map(|i| (0..ys.len()).map(move |j| (i, j)));
            chart
                .draw_series(cells.map(|(i, j)| {
                    let (x0, x1) = half(xs, i);
                    let (y0, y1) = half(ys, j);
                    // Overlap neighbours a little so that no hairlines show between cells.
                    let (ox, oy) = (0.02 * (x1 - x0), 0.02 * (y1 - y0));
                    let (x1, y1) = (x1 + ox, y1 + oy);
                    let c = diverging(p.values[grid_deg.index(i, j)], m);
                    Rectangle::new([(x0, y0), (x1, y1)], c.filled())
                }))
                .map_err(drawing)?;
        }
        root.present().map_err(drawing)?;
    }
    Ok(svg)
}

/// One line of a line plot: a label and its points.
#[derive(Debug, Clone)]
pub struct Line {
    /// Legend label.
    pub label: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
}

/// Draws stacked line plots sharing an x axis; each entry is (y label, lines).
///
/// ```
/// use dockcal::plot::{lines_svg, Line};
/// let l = Line { label: "a".into(), points: vec![(0.0, 0.0), (1.0, 1.0)] };
/// let svg = lines_svg("t", "time (s)", &[("y".into(), vec![l])]).unwrap();
/// assert!(svg.contains("<svg"));
/// ```
pub fn lines_svg(
    title: &str,
    x_label: &str,
    panels: &[(String, Vec<Line>)],
) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let h = 300 * panels.len().max(1) as u32;
        let root = SVGBackend::with_string(&mut svg, (800, h + 40)).into_drawing_area();
        root.fill(&WHITE).map_err(drawing)?;
        let root = root.titled(title, ("sans-serif", 18)).map_err(drawing)?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (area, (ylab, lines)) in areas.iter().zip(panels) {
            let pts = lines.iter().flat_map(|l| l.points.iter());
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for &(x, y) in pts {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
            if x0 >= x1 {
                x1 = x0 + 1.0;
            }
            if y0 >= y1 {
                y0 -= 0.5;
                y1 += 0.5;
            }
            let pad = 0.05 * (y1 - y0);
            let mut chart = ChartBuilder::on(area)
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(70)
                .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
                .map_err(drawing)?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(ylab.as_str())
                .draw()
                .map_err(drawing)?;
            for (k, l) in lines.iter().enumerate() {
                let color = Palette99::pick(k).to_rgba();
                chart
                    .draw_series(LineSeries::new(
                        l.points.iter().copied(),
                        color.stroke_width(2),
                    ))
                    .map_err(drawing)?
                    .label(l.label.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(drawing)?;
        }
        root.present().map_err(drawing)?;
    }
    Ok(svg)
}

/// The points of one residual panel: (x, residual) for inliers and outliers (arcsec).
#[derive(Debug, Clone, Default)]
pub struct ResidualPanel {
    /// The residuals not flagged, (pose angle in degrees, residual in arcsec).
    pub inliers: Vec<(f64, f64)>,
    /// The flagged ones, same units.
    pub outliers: Vec<(f64, f64)>,
}

/// Residuals per attitude axis (rows: yaw, roll, pitch) against each commanded
/// joint angle (columns: ψ, θ, φ), the picture a pointing-model user looks at
/// first. `panels[axis][joint]`. Every panel shares one residual scale, ±1.1 ×
/// the largest inlier; outliers are red triangles, drawn at the edge when beyond.
///
/// ```
/// use dockcal::plot::{residuals_svg, ResidualPanel};
/// let p = ResidualPanel { inliers: vec![(0.0, 0.5), (10.0, -0.4)], outliers: vec![(5.0, 60.0)] };
/// let panels: [[ResidualPanel; 3]; 3] = std::array::from_fn(|_| std::array::from_fn(|_| p.clone()));
/// let svg = residuals_svg("residuals", &panels).unwrap();
/// assert!(svg.starts_with("<svg") && svg.contains("yaw residual (arcsec)"));
/// ```
pub fn residuals_svg(title: &str, panels: &[[ResidualPanel; 3]; 3]) -> Result<String, PlotError> {
    let all = || panels.iter().flatten();
    let inlier_max = all()
        .flat_map(|p| p.inliers.iter().map(|q| q.1.abs()))
        .fold(0.0f64, f64::max);
    let any_max = all()
        .flat_map(|p| p.outliers.iter().map(|q| q.1.abs()))
        .fold(inlier_max, f64::max);
    let lim = 1.1
        * if inlier_max > 0.0 {
            inlier_max
        } else {
            any_max.max(1e-3)
        };
    let (x0, x1) = all()
        .flat_map(|p| p.inliers.iter().chain(&p.outliers).map(|q| q.0))
        .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    let (x0, x1) = if x0 < x1 {
        (x0, x1)
    } else {
        (x0.min(0.0), x0.max(0.0) + 1.0)
    };
    let pad = 0.03 * (x1 - x0);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1200, 900)).into_drawing_area();
        root.fill(&WHITE).map_err(drawing)?;
        let caption =
            format!("{title} (shared scale ±{lim:.3}\"; outliers red, at the edge when beyond)");
        let root = root.titled(&caption, ("sans-serif", 16)).map_err(drawing)?;
        let areas = root.split_evenly((3, 3));
        let axes = ["yaw", "roll", "pitch"];
        let joints = ["psi_cmd (deg)", "theta_cmd (deg)", "phi_cmd (deg)"];
        for (idx, area) in areas.iter().enumerate() {
            let (a, j) = (idx / 3, idx % 3);
            let p = &panels[a][j];
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d((x0 - pad)..(x1 + pad), -lim..lim)
                .map_err(drawing)?;
            chart
                .configure_mesh()
                .x_desc(joints[j])
                .y_desc(format!("{} residual (arcsec)", axes[a]))
                .draw()
                .map_err(drawing)?;
            chart
                .draw_series(
                    p.inliers
                        .iter()
                        .map(|&(x, y)| Circle::new((x, y), 1, BLUE.mix(0.5).filled())),
                )
                .map_err(drawing)?;
            chart
                .draw_series(p.outliers.iter().map(|&(x, y)| {
                    let y = y.clamp(-lim, lim);
                    TriangleMarker::new((x, y), 4, RED.filled())
                }))
                .map_err(drawing)?;
        }
        root.present().map_err(drawing)?;
    }
    Ok(svg)
}
