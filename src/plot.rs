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

/// One heatmap panel with its colour scale: values in `[-scale, scale]` span the colours.
#[derive(Debug, Clone)]
pub struct ScaledPanel<'a> {
    /// Panel title, units included.
    pub title: String,
    /// Values over the grid, x-major.
    pub values: &'a [f64],
    /// The colour scale's half-range (display units), shown on the panel's colour bar.
    pub scale: f64,
}

/// Draws heatmap panels, `cols` to a row, over a grid whose axes are in degrees.
/// Each panel has its own symmetric colour scale, shown on its colour bar.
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
    let scaled: Vec<ScaledPanel<'_>> = panels
        .iter()
        .map(|p| ScaledPanel {
            title: p.title.clone(),
            values: p.values,
            scale: p.values.iter().fold(0.0f64, |a, v| a.max(v.abs())),
        })
        .collect();
    scaled_heatmaps_svg(title, x_label, y_label, grid_deg, &scaled, cols)
}

/// The most cells drawn per axis of a panel: finer grids are drawn in blocks, each
/// coloured by its value of largest magnitude, so that no worst case is hidden and
/// the file stays small (9 panels of 81 × 81 points: well under 1 MB).
pub const MAX_CELLS_PER_AXIS: usize = 41;

/// Colour levels of a panel: neighbouring cells of one level are drawn as one rectangle.
const LEVELS: f64 = 24.0;

/// Blocks of an axis of `n` nodes: (first, last) node indices, at most [`MAX_CELLS_PER_AXIS`].
fn blocks(n: usize) -> Vec<(usize, usize)> {
    let k = n.div_ceil(MAX_CELLS_PER_AXIS).max(1);
    (0..n)
        .step_by(k)
        .map(|i| (i, (i + k - 1).min(n - 1)))
        .collect()
}

fn fmt_scale(m: f64) -> String {
    if m >= 0.01 || m == 0.0 {
        format!("{m:.3}")
    } else {
        format!("{m:.2e}")
    }
}

/// Draws heatmap panels with given colour scales, `cols` to a row; each panel has a
/// colour bar labelled with its scale. Panels that share a scale compare at a glance.
///
/// ```
/// use dockcal::grid::Grid2;
/// use dockcal::plot::{scaled_heatmaps_svg, ScaledPanel};
/// let g = Grid2::new(vec![0.0, 1.0], vec![0.0, 1.0]).unwrap();
/// let (a, b) = ([0.0, 10.0, -10.0, 5.0], [0.0, 0.1, -0.1, 0.05]);
/// let p = |t: &str, v: &'static [f64]| ScaledPanel { title: t.into(), values: v, scale: 10.0 };
/// let svg = scaled_heatmaps_svg("t", "x", "y", &g, &[p("before (arcsec)", &[0.0, 10.0, -10.0, 5.0]), p("after (arcsec)", &[0.0, 0.1, -0.1, 0.05])], 2).unwrap();
/// assert!(svg.contains("+10.000") && svg.contains("-10.000"));
/// # let _ = (a, b);
/// ```
pub fn scaled_heatmaps_svg(
    title: &str,
    x_label: &str,
    y_label: &str,
    grid_deg: &Grid2,
    panels: &[ScaledPanel<'_>],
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
    let (w, h) = (460 * cols as u32, 420 * rows as u32 + 40);
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(drawing)?;
        let root = root.titled(title, ("sans-serif", 18)).map_err(drawing)?;
        let areas = root.split_evenly((rows, cols));
        for (area, p) in areas.iter().zip(panels) {
            let (plot, bar) = area.split_horizontally(400);
            draw_panel(&plot, p, grid_deg, x_label, y_label)?;
            draw_colour_bar(&bar, p.scale)?;
        }
        root.present().map_err(drawing)?;
    }
    Ok(svg)
}

/// One panel's cells, in blocks and runs of one colour level.
fn draw_panel(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    p: &ScaledPanel<'_>,
    grid_deg: &Grid2,
    x_label: &str,
    y_label: &str,
) -> Result<(), PlotError> {
    let (xs, ys) = (grid_deg.xs(), grid_deg.ys());
    let edge = |a: &[f64], i: usize, hi: bool| match (hi, i) {
        (false, 0) => a[0],
        (false, i) => 0.5 * (a[i - 1] + a[i]),
        (true, i) if i + 1 == a.len() => a[i],
        (true, i) => 0.5 * (a[i] + a[i + 1]),
    };
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 14))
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
    let level = |v: f64| {
        let t = if p.scale > 0.0 {
            (v / p.scale).clamp(-1.0, 1.0)
        } else {
            0.0
        };
        (t * LEVELS).round() as i32
    };
    let (bx, by) = (blocks(xs.len()), blocks(ys.len()));
    let mut rects = Vec::new();
    for &(i0, i1) in &bx {
        // Runs along θ of one level.
        let mut run: Option<(usize, i32)> = None;
        let block_level = |j0: usize, j1: usize| {
            let v = (i0..=i1)
                .flat_map(|i| (j0..=j1).map(move |j| (i, j)))
                .map(|(i, j)| p.values[grid_deg.index(i, j)])
                .fold(0.0f64, |a, v| if v.abs() > a.abs() { v } else { a });
            level(v)
        };
        for (b, &(j0, j1)) in by.iter().enumerate() {
            let l = block_level(j0, j1);
            match run {
                Some((_, rl)) if rl == l => {}
                Some((start, rl)) => {
                    rects.push((i0, i1, by[start].0, by[b - 1].1, rl));
                    run = Some((b, l));
                }
                None => run = Some((b, l)),
            }
        }
        if let Some((start, rl)) = run {
            rects.push((i0, i1, by[start].0, by[by.len() - 1].1, rl));
        }
    }
    chart
        .draw_series(rects.into_iter().map(|(i0, i1, j0, j1, l)| {
            let (x0, x1) = (edge(xs, i0, false), edge(xs, i1, true));
            let (y0, y1) = (edge(ys, j0, false), edge(ys, j1, true));
            // Overlap neighbours a little so that no hairlines show between cells.
            let (ox, oy) = (
                0.02 * (x1 - x0),
                0.01 * (ys[ys.len() - 1] - ys[0]) / by.len() as f64,
            );
            let c = diverging(f64::from(l), LEVELS);
            Rectangle::new([(x0, y0), (x1 + ox, y1 + oy)], c.filled())
        }))
        .map_err(drawing)?;
    Ok(())
}

/// A vertical colour bar from −scale to +scale (arc-seconds, or the panel's units).
fn draw_colour_bar(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    scale: f64,
) -> Result<(), PlotError> {
    let mut chart = ChartBuilder::on(area)
        .margin_top(40)
        .margin_bottom(45)
        .margin_right(4)
        .build_cartesian_2d(0.0..1.0, -1.0..1.0)
        .map_err(drawing)?;
    let n = 2 * LEVELS as i32;
    chart
        .draw_series((0..n).map(|k| {
            let y0 = -1.0 + 2.0 * f64::from(k) / f64::from(n);
            let y1 = y0 + 2.0 / f64::from(n) + 1e-3;
            let c = diverging(0.5 * (y0 + y1), 1.0);
            Rectangle::new([(0.0, y0), (0.35, y1)], c.filled())
        }))
        .map_err(drawing)?;
    let text = |y: f64, s: String| Text::new(s, (0.38, y), ("sans-serif", 11));
    chart
        .draw_series([
            text(1.0, format!("+{}", fmt_scale(scale))),
            text(0.02, "0".into()),
            text(-0.95, format!("-{}", fmt_scale(scale))),
        ])
        .map_err(drawing)?;
    Ok(())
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
