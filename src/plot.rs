//! SVG plots (plotters): heatmaps of errors over the envelope, time histories.

use crate::grid::Grid2;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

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

/// One panel's cells on its diverging scale.
fn draw_panel(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    p: &ScaledPanel<'_>,
    grid_deg: &Grid2,
    x_label: &str,
    y_label: &str,
) -> Result<(), PlotError> {
    let level = |v: f64| {
        let t = if p.scale > 0.0 {
            (v / p.scale).clamp(-1.0, 1.0)
        } else {
            0.0
        };
        (t * LEVELS).round() as i32
    };
    let panel = LevelPanel {
        title: p.title.clone(),
        values: p.values,
        note: Vec::new(),
    };
    draw_levels(area, &panel, grid_deg, x_label, y_label, &level, |l| {
        diverging(f64::from(l), LEVELS)
    })
}

/// The runs of one level along θ of each block column: `(i0, i1, j0, j1, level)`.
fn level_runs(
    values: &[f64],
    grid_deg: &Grid2,
    level: &dyn Fn(f64) -> i32,
) -> Vec<(usize, usize, usize, usize, i32)> {
    let (bx, by) = (blocks(grid_deg.xs().len()), blocks(grid_deg.ys().len()));
    let mut rects = Vec::new();
    for &(i0, i1) in &bx {
        let mut run: Option<(usize, i32)> = None;
        // A block's colour is that of its value of largest magnitude: no worst case hidden.
        let block_level = |j0: usize, j1: usize| {
            let v = (i0..=i1)
                .flat_map(|i| (j0..=j1).map(move |j| (i, j)))
                .map(|(i, j)| values[grid_deg.index(i, j)])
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
    rects
}

/// One panel's cells, in blocks and runs of one colour level (`level` of a value,
/// `colour` of a level).
fn draw_levels(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    p: &LevelPanel<'_>,
    grid_deg: &Grid2,
    x_label: &str,
    y_label: &str,
    level: &dyn Fn(f64) -> i32,
    colour: impl Fn(i32) -> RGBColor,
) -> Result<(), PlotError> {
    let (xs, ys) = (grid_deg.xs(), grid_deg.ys());
    let edge = |a: &[f64], i: usize, hi: bool| match (hi, i) {
        (false, 0) => a[0],
        (false, i) => 0.5 * (a[i - 1] + a[i]),
        (true, i) if i + 1 == a.len() => a[i],
        (true, i) => 0.5 * (a[i] + a[i + 1]),
    };
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 15))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(xs[0]..xs[xs.len() - 1], ys[0]..ys[ys.len() - 1])
        .map_err(drawing)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 14))
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()
        .map_err(drawing)?;
    let ny = blocks(ys.len()).len();
    let rects = level_runs(p.values, grid_deg, level);
    chart
        .draw_series(rects.into_iter().map(|(i0, i1, j0, j1, l)| {
            let (x0, x1) = (edge(xs, i0, false), edge(xs, i1, true));
            let (y0, y1) = (edge(ys, j0, false), edge(ys, j1, true));
            // Overlap neighbours a little so that no hairlines show between cells.
            let (ox, oy) = (
                0.02 * (x1 - x0),
                0.01 * (ys[ys.len() - 1] - ys[0]) / ny as f64,
            );
            Rectangle::new([(x0, y0), (x1 + ox, y1 + oy)], colour(l).filled())
        }))
        .map_err(drawing)?;
    if !p.note.is_empty() {
        let (xm, ym) = (
            0.5 * (xs[0] + xs[xs.len() - 1]),
            0.5 * (ys[0] + ys[ys.len() - 1]),
        );
        let dy = 0.08 * (ys[ys.len() - 1] - ys[0]);
        let (dx, n) = (0.42 * (xs[xs.len() - 1] - xs[0]), p.note.len() as f64);
        let top = ym + 0.5 * dy * n;
        chart
            .draw_series([Rectangle::new(
                [(xm - dx, top + 0.6 * dy), (xm + dx, top - dy * (n - 0.4))],
                WHITE.mix(0.85).filled(),
            )])
            .map_err(drawing)?;
        let style = ("sans-serif", 16)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Center));
        chart
            .draw_series(
                p.note
                    .iter()
                    .enumerate()
                    .map(|(k, t)| Text::new(t.clone(), (xm, top - dy * k as f64), style.clone())),
            )
            .map_err(drawing)?;
    }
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
    let text = |y: f64, s: String| Text::new(s, (0.38, y), ("sans-serif", 14));
    chart
        .draw_series([
            text(1.0, format!("+{}", fmt_scale(scale))),
            text(0.02, "0".into()),
            text(-0.95, format!("-{}", fmt_scale(scale))),
        ])
        .map_err(drawing)?;
    Ok(())
}

/// One attitude axis of a before/after heatmap pair: |error| (arcsec) over the grid
/// without and with the table, and the floor below which an error is not told apart.
#[derive(Debug, Clone)]
pub struct FloorRow<'a> {
    /// The axis' name (`yaw`, `roll`, `pitch`).
    pub axis: String,
    /// |error| without the table (arcsec), x-major.
    pub before: &'a [f64],
    /// |error| with the table (arcsec), x-major.
    pub after: &'a [f64],
    /// The floor (arcsec, > 0): the 95 % bound on the real rig, or a stated tolerance.
    pub floor: f64,
}

/// The colour of a cell at or below the floor: a pale green, apart from the scale.
const FLOOR_COLOUR: RGBColor = RGBColor(200, 230, 201);

/// Sequential colour for level `l` in `0..=LEVELS` (light yellow → dark red); `-1`: the floor.
fn sequential(l: i32) -> RGBColor {
    if l < 0 {
        return FLOOR_COLOUR;
    }
    let t = f64::from(l) / LEVELS;
    let mix = |a: f64, b: f64| (a + (b - a) * t) as u8;
    RGBColor(mix(255.0, 140.0), mix(237.0, 10.0), mix(160.0, 20.0))
}

/// The level of |v| on a log scale from `floor` to `top` (`-1` at or below the floor).
fn log_level(v: f64, floor: f64, top: f64) -> i32 {
    let v = v.abs();
    if v <= floor || !v.is_finite() {
        return -1;
    }
    let t = ((v / floor).ln() / (top / floor).ln()).clamp(0.0, 1.0);
    (t * LEVELS).round() as i32
}

/// The smallest and largest |value|.
fn abs_range(v: &[f64]) -> (f64, f64) {
    v.iter().fold((f64::MAX, 0.0f64), |(a, b), x| {
        (a.min(x.abs()), b.max(x.abs()))
    })
}

/// `lo to hi"` of the values' magnitudes.
fn range_text(v: &[f64]) -> String {
    let (lo, hi) = abs_range(v);
    format!("{} to {}″", fmt_scale(lo), fmt_scale(hi))
}

/// What a panel's overlay says when its cells show one or two colour levels only: the
/// before panel's error is uniform on the shared scale, or everything after is at or
/// below the floor. Empty when the colours speak for themselves.
fn uniform_note(v: &[f64], level: &dyn Fn(f64) -> i32, floor: f64, after: bool) -> Vec<String> {
    let (lo, hi) = abs_range(v);
    if after && hi <= floor {
        return vec![
            "every point at or below".into(),
            format!("the floor {}″", fmt_scale(floor)),
            format!("(model-only, at most {}″)", fmt_scale(hi)),
        ];
    }
    let (l0, l1) = (level(lo), level(hi));
    if !after && l1 - l0 <= 1 {
        return vec![
            "nearly uniform on this scale:".into(),
            format!("{} to {}″", fmt_scale(lo), fmt_scale(hi)),
        ];
    }
    Vec::new()
}

/// Draws, per attitude axis, |error| before and after the table on one shared log
/// colour scale (from the row's floor to the largest |error| before), the cells at or
/// below the floor in a colour of their own: what is left after the table reads
/// against the floor (the 95 % bound on the real rig), not against its own maximum.
/// Each panel's caption gives its range and, after, how much of it is above the floor.
///
/// ```
/// use dockcal::grid::Grid2;
/// use dockcal::plot::{floor_heatmaps_svg, FloorRow};
/// let g = Grid2::new(vec![0.0, 1.0], vec![0.0, 1.0]).unwrap();
/// let (b, a) = ([12.0, 12.2, 12.1, 12.0], [2e-4, 1e-4, 0.3, 1e-4]);
/// let row = FloorRow { axis: "yaw".into(), before: &b, after: &a, floor: 0.09 };
/// let svg = floor_heatmaps_svg("t", "psi (deg)", "theta (deg)", &g, &[row]).unwrap();
/// assert!(svg.contains("1 of 4 points above the floor"), "{svg}");
/// ```
pub fn floor_heatmaps_svg(
    title: &str,
    x_label: &str,
    y_label: &str,
    grid_deg: &Grid2,
    rows: &[FloorRow<'_>],
) -> Result<String, PlotError> {
    for r in rows {
        for (what, v) in [("before", r.before), ("after", r.after)] {
            if v.len() != grid_deg.len() {
                return Err(PlotError::PanelSize {
                    panel: format!("{} {what}", r.axis),
                    values: v.len(),
                    nodes: grid_deg.len(),
                });
            }
        }
    }
    let mut svg = String::new();
    let (w, h) = (1040u32, 400 * rows.len().max(1) as u32 + 40);
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(drawing)?;
        let root = root.titled(title, ("sans-serif", 17)).map_err(drawing)?;
        let areas = root.split_evenly((rows.len().max(1), 1));
        for (area, r) in areas.iter().zip(rows) {
            let floor = if r.floor > 0.0 { r.floor } else { 1e-6 };
            let top = r.before.iter().fold(floor * 10.0, |m, v| m.max(v.abs()));
            let (left, rest) = area.split_horizontally(430);
            let (right, bar) = rest.split_horizontally(430);
            let above = r.after.iter().filter(|v| v.abs() > floor).count();
            let after_caption = if above == 0 {
                format!(
                    "{} after: {}, all below the floor",
                    r.axis,
                    range_text(r.after)
                )
            } else {
                format!(
                    "{} after: {}, {above} of {} points above the floor",
                    r.axis,
                    range_text(r.after),
                    r.after.len()
                )
            };
            let level = |v: f64| log_level(v, floor, top);
            let before = LevelPanel {
                title: format!("{} before (no table): {}", r.axis, range_text(r.before)),
                values: r.before,
                note: uniform_note(r.before, &level, floor, false),
            };
            draw_levels(
                &left, &before, grid_deg, x_label, y_label, &level, sequential,
            )?;
            let after = LevelPanel {
                title: after_caption,
                values: r.after,
                note: uniform_note(r.after, &level, floor, true),
            };
            draw_levels(
                &right, &after, grid_deg, x_label, y_label, &level, sequential,
            )?;
            draw_floor_bar(&bar, floor, top)?;
        }
        root.present().map_err(drawing)?;
    }
    Ok(svg)
}

/// A panel drawn by colour level: its caption and values (x-major).
struct LevelPanel<'a> {
    title: String,
    values: &'a [f64],
    /// Lines written over the middle of the panel (empty: none).
    note: Vec<String>,
}

/// A log colour bar from the floor to `top` (arcsec), the floor's colour beneath it.
fn draw_floor_bar(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    floor: f64,
    top: f64,
) -> Result<(), PlotError> {
    let mut chart = ChartBuilder::on(area)
        .margin_top(40)
        .margin_bottom(50)
        .margin_right(2)
        .build_cartesian_2d(0.0..1.0, -0.15..1.0)
        .map_err(drawing)?;
    let n = LEVELS as i32;
    let mut cells: Vec<Rectangle<(f64, f64)>> = (0..=n)
        .map(|l| {
            let y0 = f64::from(l) / f64::from(n + 1);
            let y1 = y0 + 1.0 / f64::from(n + 1) + 1e-3;
            Rectangle::new([(0.0, y0), (0.22, y1)], sequential(l).filled())
        })
        .collect();
    cells.push(Rectangle::new(
        [(0.0, -0.15), (0.22, -0.03)],
        FLOOR_COLOUR.filled(),
    ));
    chart.draw_series(cells).map_err(drawing)?;
    let text = |y: f64, s: String| Text::new(s, (0.25, y), ("sans-serif", 14));
    let mid = (floor * top).sqrt();
    chart
        .draw_series([
            text(1.0, format!("{}″", fmt_scale(top))),
            text(0.52, format!("{}″", fmt_scale(mid))),
            text(0.05, format!("{}″", fmt_scale(floor))),
            text(-0.1, "≤ floor".into()),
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

/// Above this many inliers a residual panel is binned: per x bin the inliers' range (a
/// thin bar) and mean ± 1σ (a thick one), so that the figure stays small (tens of kB)
/// whatever the log's length; outliers are always drawn one by one.
pub const MAX_POINTS_PER_PANEL: usize = 120;

/// Bins of a binned residual panel along x.
const RESIDUAL_BINS: usize = 40;

/// Per x bin of `pts` over `[x0, x1]`: (bin centre, min, max, mean, σ) of the residuals.
fn residual_bins(pts: &[(f64, f64)], x0: f64, x1: f64) -> Vec<(f64, f64, f64, f64, f64)> {
    let width = (x1 - x0) / RESIDUAL_BINS as f64;
    let mut acc = vec![(f64::MAX, f64::MIN, 0.0, 0.0, 0usize); RESIDUAL_BINS];
    for &(x, y) in pts {
        let b = (((x - x0) / width).floor().max(0.0) as usize).min(RESIDUAL_BINS - 1);
        let a = &mut acc[b];
        *a = (a.0.min(y), a.1.max(y), a.2 + y, a.3 + y * y, a.4 + 1);
    }
    acc.iter()
        .enumerate()
        .filter(|(_, a)| a.4 > 0)
        .map(|(b, &(lo, hi, sum, sq, n))| {
            let mean = sum / n as f64;
            let var = (sq / n as f64 - mean * mean).max(0.0);
            (x0 + (b as f64 + 0.5) * width, lo, hi, mean, var.sqrt())
        })
        .collect()
}

/// Residuals per attitude axis (rows: yaw, roll, pitch) against each commanded
/// joint angle (columns: ψ, θ, φ), the picture a pointing-model user looks at
/// first. `panels[axis][joint]`. Every panel shares one residual scale, ±1.1 ×
/// the largest inlier; outliers are red triangles, drawn at the edge when beyond.
/// A panel of more than [`MAX_POINTS_PER_PANEL`] inliers is binned along x (the
/// caption says so).
///
/// ```
/// use dockcal::plot::{residuals_svg, ResidualPanel};
/// let p = ResidualPanel { inliers: vec![(0.0, 0.5), (10.0, -0.4)], outliers: vec![(5.0, 60.0)] };
/// let panels: [[ResidualPanel; 3]; 3] = std::array::from_fn(|_| std::array::from_fn(|_| p.clone()));
/// let svg = residuals_svg("residuals", &panels).unwrap();
/// assert!(svg.starts_with("<svg") && svg.contains("yaw residual (arcsec)"));
/// assert!(!svg.contains("binned"));
/// // A long log's panels are binned: a figure of a few tens of kB.
/// let many = ResidualPanel { inliers: (0..5000).map(|k| (k as f64 / 500.0, (k as f64).sin())).collect(), outliers: vec![] };
/// let panels: [[ResidualPanel; 3]; 3] = std::array::from_fn(|_| std::array::from_fn(|_| many.clone()));
/// let svg = residuals_svg("residuals", &panels).unwrap();
/// assert!(svg.contains("binned") && svg.len() < 150_000, "{}", svg.len());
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
    let binned = all().any(|p| p.inliers.len() > MAX_POINTS_PER_PANEL);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1040, 840)).into_drawing_area();
        root.fill(&WHITE).map_err(drawing)?;
        let how = if binned {
            "; inliers binned along x: range thin, mean ± 1σ thick"
        } else {
            ""
        };
        let caption = format!(
            "{title} (shared scale ±{lim:.3}″; outliers red, at the edge when beyond{how})"
        );
        let root = root.titled(&caption, ("sans-serif", 15)).map_err(drawing)?;
        let areas = root.split_evenly((3, 3));
        for (idx, area) in areas.iter().enumerate() {
            let (a, j) = (idx / 3, idx % 3);
            residual_panel(area, &panels[a][j], a, j, (x0, x1), lim)?;
        }
        root.present().map_err(drawing)?;
    }
    Ok(svg)
}

/// One residual panel: axis `a` against joint `j`, over x `(x0, x1)` and ±`lim`.
fn residual_panel(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    p: &ResidualPanel,
    a: usize,
    j: usize,
    (x0, x1): (f64, f64),
    lim: f64,
) -> Result<(), PlotError> {
    let axes = ["yaw", "roll", "pitch"];
    let joints = ["psi_cmd (deg)", "theta_cmd (deg)", "phi_cmd (deg)"];
    let pad = 0.03 * (x1 - x0);
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d((x0 - pad)..(x1 + pad), -lim..lim)
        .map_err(drawing)?;
    chart
        .configure_mesh()
        .max_light_lines(0)
        .x_labels(6)
        .y_labels(7)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 14))
        .x_desc(joints[j])
        .y_desc(format!("{} residual (arcsec)", axes[a]))
        .draw()
        .map_err(drawing)?;
    if p.inliers.len() > MAX_POINTS_PER_PANEL {
        let bins = residual_bins(&p.inliers, x0, x1);
        let thin = BLUE.mix(0.35).stroke_width(1);
        let thick = BLUE.mix(0.8).stroke_width(4);
        chart
            .draw_series(bins.iter().flat_map(|&(x, lo, hi, m, sd)| {
                [
                    PathElement::new(vec![(x, lo), (x, hi)], thin),
                    PathElement::new(vec![(x, m - sd), (x, m + sd)], thick),
                ]
            }))
            .map_err(drawing)?;
    } else {
        chart
            .draw_series(
                p.inliers
                    .iter()
                    .map(|&(x, y)| Circle::new((x, y), 2, BLUE.mix(0.5).filled())),
            )
            .map_err(drawing)?;
    }
    chart
        .draw_series(p.outliers.iter().map(|&(x, y)| {
            let y = y.clamp(-lim, lim);
            TriangleMarker::new((x, y), 4, RED.filled())
        }))
        .map_err(drawing)?;
    Ok(())
}
