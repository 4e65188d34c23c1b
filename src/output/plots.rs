//! SVG figures of an analysis (plotters, SVG backend only — no font or bitmap dependencies;
//! text is laid out with plotters' built-in size estimate and rendered by the SVG viewer):
//!
//! * `run_NN_<kind>.svg` — each run top-down: ground truth and every method's odometry, start
//!   and end markers, the 2-σ position ellipse of eq. 9 at the end; equal axis scaling.
//! * `final_errors.svg` — final position error per method, one point per run (CW/CCW/other
//!   coloured and offset), mean ± standard deviation per method (cf. the paper's Fig. 11).
//! * `back_and_forth_spread.svg` — the non-systematic spread: x–y scatter of the
//!   back-and-forth end errors with their sample 2-σ ellipse (equal axes), and a histogram of
//!   the heading errors.
//!
//! * `segmentation.svg` — the whole recording top-down as the segmentation found it: the
//!   ground truth (or first trajectory) in grey, each run on it coloured by kind, every leg
//!   labelled "#r.l" at its middle (run and leg index), every stop a black dot, every hand
//!   repositioning a magenta arrow from the pose before to the pose after (a ring for a turn
//!   in place), labelled with its shift and turn; equal axes.
//! * `trajectory_method.svg` — the trajectory method top-down over the whole recording: the
//!   moving reference (or ground truth) it was fitted to and the sensor's path predicted by
//!   the wheel odometry before (nominal) and after calibration, restarted on the reference
//!   after each hand move or gap.
//! * `trajectory_residuals.svg` — the trajectory method's residuals per interval against
//!   time, x, y (mm) and θ (deg) in three panels; intervals rejected by the outlier test are
//!   red crosses, the ones used blue dots.
//!
//! [`figures`] draws the figures that the scene has data for as SVG text (what the HTML report
//! inlines); [`write_plots`] writes them and returns their paths.

use super::atomic::write_atomic;
use super::{RunMarker, Scene, Trajectory};
use crate::model::covariance::{position_ellipse, Cov3};
use crate::model::Pose2;
use anyhow::{anyhow, Context, Result};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::io::Write;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// Figure size, px.
const SIZE: (u32, u32) = (1150, 760);
/// Most vertices drawn per polyline (longer trajectories are decimated for the figure).
pub(crate) const MAX_LINE_POINTS: usize = 4000;
/// How far a drawn map line may depart from the polyline through all its vertices, px: half
/// a pixel, what the vertices' rounding to whole pixels (the SVG's coordinates) already moves
/// them ([`thin_to_pixels`]).
const LINE_TOLERANCE_PX: f64 = 0.5;
const MARGIN: u32 = 12;
const X_LABEL_AREA: u32 = 45;
const Y_LABEL_AREA: u32 = 70;

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// One figure as SVG text, with the file name `write_plots` gives it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Figure {
    /// `segmentation.svg`, `run_03_square_cw.svg`, … (see the module documentation).
    pub name: String,
    pub svg: String,
}

/// A figure maker: the scene → the SVG, or None without the data for it.
type Maker = fn(&Scene) -> Result<Option<String>>;

/// The whole-recording figures, in the order they are written.
const FIGURES: [(&str, Maker); 6] = [
    ("segmentation.svg", segmentation_figure),
    ("final_errors.svg", final_errors_figure),
    ("back_and_forth_spread.svg", spread_figure),
    ("trajectory_method.svg", trajectory_method_figure),
    ("trajectory_residuals.svg", residuals_figure),
    ("effective_wheelbase.svg", slip_figure),
];

/// One figure to draw: a run's map or a whole-recording figure.
enum Job<'a> {
    Run(&'a RunMarker),
    Whole(Maker),
}

/// The figures the scene has data for whose file name `wanted` accepts (asked before a
/// figure is drawn, so the unwanted cost nothing): the per-run maps first, then the
/// whole-recording figures, drawn on a thread each (they are independent). No I/O: what
/// `write_plots` writes and the HTML report inlines.
pub fn figures(scene: &Scene, wanted: impl Fn(&str) -> bool) -> Result<Vec<Figure>> {
    let mut jobs: Vec<(String, Job<'_>)> = Vec::new();
    for run in &scene.runs {
        let name = format!("run_{:02}_{}.svg", run.id, file_safe(&run.kind));
        jobs.push((name, Job::Run(run)));
    }
    for (name, make) in FIGURES {
        jobs.push((name.to_string(), Job::Whole(make)));
    }
    jobs.retain(|(name, _)| wanted(name));
    let drawn: Vec<Result<Option<String>>> = std::thread::scope(|s| {
        let handles: Vec<_> = jobs
            .iter()
            .map(|(_, job)| {
                s.spawn(move || match job {
                    Job::Run(run) => run_figure(scene, run),
                    Job::Whole(make) => make(scene),
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow!("drawing a figure panicked")))
            })
            .collect()
    });
    let mut out = Vec::new();
    for ((name, _), svg) in jobs.into_iter().zip(drawn) {
        if let Some(svg) = svg? {
            out.push(Figure { name, svg });
        }
    }
    Ok(out)
}

/// Writes every figure the scene has data for into `dir` (created if missing) and returns the
/// paths written. Existing files are replaced only with `force`.
pub fn write_plots(scene: &Scene, dir: &Path, force: bool) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create plot directory {}", dir.display()))?;
    figures(scene, |_| true)?
        .iter()
        .map(|f| save(dir, &f.name, &f.svg, force))
        .collect()
}

fn save(dir: &Path, name: &str, svg: &str, force: bool) -> Result<PathBuf> {
    let path = dir.join(name);
    write_atomic(&path, force, |w| Ok(w.write_all(svg.as_bytes())?))?;
    Ok(path)
}

fn file_safe(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
}

/// Renders into an SVG string; `draw` gets the whole canvas, already filled white.
fn render(size: (u32, u32), draw: impl FnOnce(&Area<'_>) -> Result<()>) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        draw(&root)?;
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

fn plot_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing failed: {e:?}")
}

// ---------------------------------------------------------------------------------------
// Colours and styles

/// The plotters colour of a method (see [`super::method_rgb`]).
pub fn method_color(method: &str, index: usize) -> RGBColor {
    let [r, g, b] = super::method_rgb(method, index);
    RGBColor(r, g, b)
}

fn is_truth(method: &str) -> bool {
    super::is_ground_truth(method)
}

/// Direction group of a run kind, for colouring: 0 CW, 1 CCW, 2 other.
fn kind_group(kind: &str) -> usize {
    if kind.ends_with("_ccw") || kind == "ccw" {
        1
    } else if kind.ends_with("_cw") || kind == "cw" {
        0
    } else {
        2
    }
}

const GROUP_NAMES: [&str; 3] = ["CW runs", "CCW runs", "other runs"];
const GROUP_COLORS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(120, 120, 120),
];

fn title_font() -> TextStyle<'static> {
    ("sans-serif", 22).into_font().into()
}

fn caption(scene: &Scene, what: &str) -> String {
    if scene.recording.is_empty() {
        what.to_string()
    } else {
        format!("{what} — {}", short_recording(&scene.recording))
    }
}

/// A recording's name for a title: file names without their directories, the first two and
/// how many more ("a.mcap, b.bag + 3 more").
pub(crate) fn short_recording(names: &str) -> String {
    let files: Vec<&str> = names
        .split(", ")
        .map(|p| p.rsplit(['/', '\\']).next().unwrap_or(p))
        .collect();
    match files.len() {
        0..=2 => files.join(", "),
        n => format!("{}, {} + {} more", files[0], files[1], n - 2),
    }
}

/// Where a label belongs: its pixel on the chart and its data coordinates.
type HandLabelAt = ((i32, i32), (f64, f64));

/// Pixel radius within which leg middles count as one place on the segmentation map.
pub(crate) const LABEL_PLACE_PX: i32 = 40;

/// Groups points (pixels) into places: each point joins the first place whose first point
/// lies within `radius`, else starts a new one. Returns (first point, members) in order.
pub(crate) fn label_places(pixels: &[(i32, i32)], radius: i32) -> Vec<(usize, Vec<usize>)> {
    let mut places: Vec<(usize, Vec<usize>)> = Vec::new();
    for (i, &(x, y)) in pixels.iter().enumerate() {
        let near = places.iter_mut().find(|(f, _)| {
            let (fx, fy) = pixels[*f];
            let (dx, dy) = (i64::from(x - fx), i64::from(y - fy));
            dx * dx + dy * dy <= i64::from(radius) * i64::from(radius)
        });
        match near {
            Some((_, members)) => members.push(i),
            None => places.push((i, vec![i])),
        }
    }
    places
}

/// "#r.l" labels of (run, leg) pairs, compacted: runs with the same leg index in a row as a
/// range ("#1–6.1"), at most `max_parts` parts and then "+N more".
pub(crate) fn compact_legs(legs: &[(usize, usize)], max_parts: usize) -> String {
    let mut by_leg: Vec<(usize, Vec<usize>)> = Vec::new();
    for &(run, leg) in legs {
        match by_leg.iter_mut().find(|(l, _)| *l == leg) {
            Some((_, runs)) => runs.push(run),
            None => by_leg.push((leg, vec![run])),
        }
    }
    let mut parts = Vec::new();
    for (leg, mut runs) in by_leg {
        runs.sort_unstable();
        runs.dedup();
        let mut i = 0;
        while i < runs.len() {
            let mut j = i;
            while j + 1 < runs.len() && runs[j + 1] == runs[j] + 1 {
                j += 1;
            }
            parts.push(if j > i {
                format!("#{}–{}.{leg}", runs[i], runs[j])
            } else {
                format!("#{}.{leg}", runs[i])
            });
            i = j + 1;
        }
    }
    if parts.len() > max_parts {
        let more = parts.len() - max_parts;
        parts.truncate(max_parts);
        format!("{} +{more} more", parts.join(", "))
    } else {
        parts.join(", ")
    }
}

// ---------------------------------------------------------------------------------------
// Geometry helpers

/// Axis-aligned bounds that grow to include points.
#[derive(Clone, Copy, Debug)]
struct Bounds {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Bounds {
    fn empty() -> Self {
        Bounds {
            x0: f64::INFINITY,
            x1: f64::NEG_INFINITY,
            y0: f64::INFINITY,
            y1: f64::NEG_INFINITY,
        }
    }

    fn add(&mut self, x: f64, y: f64) {
        if x.is_finite() && y.is_finite() {
            self.x0 = self.x0.min(x);
            self.x1 = self.x1.max(x);
            self.y0 = self.y0.min(y);
            self.y1 = self.y1.max(y);
        }
    }

    /// Ranges with a `pad` fraction on each side and the same metres per pixel on both axes
    /// for a plotting area of `px` pixels; at least `min_extent` wide and high.
    fn equal_scale(&self, px: (u32, u32), pad: f64, min_extent: f64) -> (Range<f64>, Range<f64>) {
        let (w, h) = (
            (self.x1 - self.x0).max(min_extent),
            (self.y1 - self.y0).max(min_extent),
        );
        let (pw, ph) = (f64::from(px.0.max(1)), f64::from(px.1.max(1)));
        let scale = (w / pw).max(h / ph) * (1.0 + 2.0 * pad);
        let (cx, cy) = (0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1));
        let (hw, hh) = (0.5 * scale * pw, 0.5 * scale * ph);
        (cx - hw..cx + hw, cy - hh..cy + hh)
    }

    /// Ranges with a `pad` fraction, independently per axis.
    fn padded(&self, pad: f64, min_extent: f64) -> (Range<f64>, Range<f64>) {
        let pad_range = |a: f64, b: f64| {
            let e = (b - a).max(min_extent);
            let c = 0.5 * (a + b);
            c - e * (0.5 + pad)..c + e * (0.5 + pad)
        };
        (pad_range(self.x0, self.x1), pad_range(self.y0, self.y1))
    }
}

/// Pixel size of the plotting area a chart with our margins and label areas gets in `area`.
fn plot_pixels(area: &Area<'_>) -> (u32, u32) {
    let (w, h) = area.dim_in_pixel();
    (
        w.saturating_sub(2 * MARGIN + Y_LABEL_AREA),
        h.saturating_sub(2 * MARGIN + X_LABEL_AREA),
    )
}

/// Closed polyline of an ellipse with semi-axes `a`, `b`, major axis at `angle`, centred at
/// (`cx`, `cy`).
pub fn ellipse_points(cx: f64, cy: f64, a: f64, b: f64, angle: f64, n: usize) -> Vec<(f64, f64)> {
    let (s, c) = angle.sin_cos();
    (0..=n)
        .map(|i| {
            let t = std::f64::consts::TAU * i as f64 / n as f64;
            let (u, v) = (a * t.cos(), b * t.sin());
            (cx + c * u - s * v, cy + s * u + c * v)
        })
        .collect()
}

/// 2-σ ellipse (a, b, angle) of a 2×2 position covariance.
pub fn ellipse_2sigma(cov: &[[f64; 2]; 2]) -> (f64, f64, f64) {
    let mut p = Cov3::zeros();
    p[(0, 0)] = cov[0][0];
    p[(0, 1)] = cov[0][1];
    p[(1, 0)] = cov[1][0];
    p[(1, 1)] = cov[1][1];
    position_ellipse(&p, 2.0)
}

/// The poses of `traj` inside [start, end] ns, decimated to at most `max` vertices (the last
/// pose is always kept). The times are ascending (as in every scene trajectory): the window
/// is found by bisection, so a hundred legs' labels on a long recording cost no scans.
fn window(traj: &Trajectory, start: i64, end: i64, max: usize) -> Vec<(f64, f64)> {
    let n = traj.t_ns.len().min(traj.x.len()).min(traj.y.len());
    let t = &traj.t_ns[..n];
    let (i0, i1) = (
        t.partition_point(|&x| x < start),
        t.partition_point(|&x| x <= end),
    );
    let idx: Vec<usize> = (i0..i1.max(i0)).collect();
    let step = idx.len().div_ceil(max.max(2)).max(1);
    let mut pts: Vec<(f64, f64)> = idx
        .iter()
        .step_by(step)
        .map(|&i| (traj.x[i], traj.y[i]))
        .collect();
    if let Some(&last) = idx.last() {
        if idx.len() > 1 && !(idx.len() - 1).is_multiple_of(step) {
            pts.push((traj.x[last], traj.y[last]));
        }
    }
    pts.retain(|p| p.0.is_finite() && p.1.is_finite());
    pts
}

// ---------------------------------------------------------------------------------------
// Legends drawn beside the chart (never over the data)

/// The symbol of a legend entry.
#[derive(Clone, Copy, Debug)]
enum Mark {
    Line(RGBColor, u32),
    Dot(RGBColor),
    Ring(RGBColor),
    Triangle(RGBColor),
    Cross(RGBColor),
}

/// Width of the legend panel beside a chart, px.
const LEGEND_W: u32 = 250;

/// Draws `items` top-down in `area` (pixel coordinates), wrapping long labels.
fn draw_side_legend(area: &Area<'_>, items: &[(String, Mark)]) -> Result<()> {
    let font = ("sans-serif", 15).into_font().color(&RGBColor(30, 30, 30));
    let mut y = MARGIN as i32 + 14;
    for (label, mark) in items {
        let (x0, x1, ym) = (8, 34, y + 8);
        match *mark {
            Mark::Line(c, w) => area.draw(&PathElement::new(
                vec![(x0, ym), (x1, ym)],
                c.stroke_width(w),
            )),
            Mark::Dot(c) => area.draw(&Circle::new((21, ym), 5, c.filled())),
            Mark::Ring(c) => area.draw(&Circle::new((21, ym), 5, c.stroke_width(2))),
            Mark::Triangle(c) => area.draw(&TriangleMarker::new((21, ym), 6, c.filled())),
            Mark::Cross(c) => area.draw(&Cross::new((21, ym), 5, c.stroke_width(2))),
        }
        .map_err(plot_err)?;
        for (k, line) in wrap(label, 30).iter().enumerate() {
            area.draw(&Text::new(
                line.clone(),
                (42, y + 20 * k as i32),
                font.clone(),
            ))
            .map_err(plot_err)?;
            if k > 0 {
                y += 20;
            }
        }
        y += 26;
    }
    Ok(())
}

/// Splits `s` at spaces into lines of about `width` characters.
fn wrap(s: &str, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in s.split(' ') {
        match lines.last_mut() {
            Some(l) if l.chars().count() + 1 + word.chars().count() <= width => {
                l.push(' ');
                l.push_str(word);
            }
            _ => lines.push(word.to_string()),
        }
    }
    lines
}

type Chart2<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart with our margins, label areas, fonts and a light grid.
fn chart<'a, 'b>(
    area: &'a Area<'b>,
    xr: Range<f64>,
    yr: Range<f64>,
    caption: Option<&str>,
) -> Result<Chart2<'a, 'b>> {
    let mut b = ChartBuilder::on(area);
    b.margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA);
    if let Some(c) = caption {
        b.caption(c, ("sans-serif", 17));
    }
    b.build_cartesian_2d(xr, yr).map_err(plot_err)
}

/// A top-down map of `b` on `plot`: equal metres per pixel on both axes (at least
/// `min_extent` m), labelled axes and grid.
fn map_chart<'a, 'b>(plot: &'a Area<'b>, b: &Bounds, min_extent: f64) -> Result<Chart2<'a, 'b>> {
    let (xr, yr) = b.equal_scale(plot_pixels(plot), 0.05, min_extent);
    let (fx, fy) = (
        tick_format(xr.end - xr.start),
        tick_format(yr.end - yr.start),
    );
    let mut chart = chart(plot, xr, yr, None)?;
    mesh(&mut chart, "x [m]", "y [m]", &fx, &fy)?;
    Ok(chart)
}

/// Axis labels with fitting decimals for a range of `extent`.
fn tick_format(extent: f64) -> impl Fn(&f64) -> String {
    let decimals = if extent >= 20.0 {
        0
    } else if extent >= 2.0 {
        1
    } else {
        2
    };
    move |v: &f64| format!("{v:.decimals$}")
}

fn mesh(
    chart: &mut Chart2<'_, '_>,
    x_desc: &str,
    y_desc: &str,
    fx: &dyn Fn(&f64) -> String,
    fy: &dyn Fn(&f64) -> String,
) -> Result<()> {
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(fx)
        .y_label_formatter(fy)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(RGBColor(242, 242, 242))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()
        .map_err(plot_err)
}

/// Draws the polyline through `pts` (a trajectory on a map) with the vertices that show:
/// [`thin_to_pixels`] on the chart's pixels. A straight leg of a thousand samples is drawn as
/// its two ends; what the figure shows stays within [`LINE_TOLERANCE_PX`] of the line through
/// every sample, and its text (plotters formats every vertex) is a fraction.
fn draw_map_line(chart: &mut Chart2<'_, '_>, pts: &[(f64, f64)], style: ShapeStyle) -> Result<()> {
    let kept = thin_to_pixels(pts, pixel_map(chart), LINE_TOLERANCE_PX);
    chart
        .draw_series(LineSeries::new(kept, style))
        .map_err(plot_err)?;
    Ok(())
}

/// The chart's map from data to pixels, `chart.backend_coord` computed as plotters does
/// for `f64` axes (`Ranged::map` of `RangedCoordf64`), without its per-point call chain
/// (a thousand instructions a point in the unoptimised dev build). A test checks the two
/// agree.
fn pixel_map(chart: &Chart2<'_, '_>) -> impl Fn(&(f64, f64)) -> (i32, i32) {
    let (xr, yr) = (chart.x_range(), chart.y_range());
    // The ends of the ranges land exactly on the pixel limits.
    let lo = chart.backend_coord(&(xr.start, yr.start));
    let hi = chart.backend_coord(&(xr.end, yr.end));
    let axis = move |v: f64, r: &Range<f64>, l0: i32, l1: i32| -> i32 {
        #[allow(clippy::float_cmp)]
        if r.end == r.start {
            return (l1 - l0) / 2;
        }
        let logic = (v - r.start) / (r.end - r.start);
        let actual = l1 - l0;
        if actual == 0 {
            return l1;
        }
        if logic.is_infinite() {
            return if logic.is_sign_positive() { l1 } else { l0 };
        }
        if actual > 0 {
            l0 + (f64::from(actual) * logic + 1e-3).floor() as i32
        } else {
            l0 + (f64::from(actual) * logic - 1e-3).ceil() as i32
        }
    };
    move |p| (axis(p.0, &xr, lo.0, hi.0), axis(p.1, &yr, lo.1, hi.1))
}

/// The points of the polyline `pts` a figure needs at its pixels (`pixel` maps a point to
/// its pixel, as the chart draws it): consecutive points on one pixel drawn once, and of
/// the rest those that Douglas–Peucker keeps for the pixels' polyline at `tolerance_px`
/// (every point left out lies within `tolerance_px` of the segment between its kept
/// neighbours; distances to the segment, so a reversal on a line keeps its turning point).
/// The first and last pixels are always kept.
pub(crate) fn thin_to_pixels(
    pts: &[(f64, f64)],
    pixel: impl Fn(&(f64, f64)) -> (i32, i32),
    tolerance_px: f64,
) -> Vec<(f64, f64)> {
    // The points on distinct pixels (in a row), and those pixels.
    let mut kept_pts: Vec<(f64, f64)> = Vec::with_capacity(pts.len());
    let mut px: Vec<(f64, f64)> = Vec::with_capacity(pts.len());
    let mut last = None;
    for p in pts {
        let q = pixel(p);
        if last != Some(q) {
            kept_pts.push(*p);
            px.push((f64::from(q.0), f64::from(q.1)));
            last = Some(q);
        }
    }
    let n = px.len();
    if n <= 2 {
        return kept_pts;
    }
    // Douglas–Peucker over stretches of at most THIN_STRETCH pixels (their ends kept): a few
    // more vertices, and its cost n·log(stretch) instead of up to n² on a recording's loops.
    const THIN_STRETCH: usize = 256;
    let mut keep = vec![false; n];
    let tol2 = tolerance_px * tolerance_px;
    let mut stack: Vec<(usize, usize)> = (0..n - 1)
        .step_by(THIN_STRETCH)
        .map(|a| (a, (a + THIN_STRETCH).min(n - 1)))
        .collect();
    for &(a, b) in &stack {
        keep[a] = true;
        keep[b] = true;
    }
    while let Some((a, b)) = stack.pop() {
        let (far, d2) = farthest_from_segment(&px[a..=b]);
        if d2 > tol2 {
            let far = a + far;
            keep[far] = true;
            stack.push((a, far));
            stack.push((far, b));
        }
    }
    kept_pts
        .into_iter()
        .zip(keep)
        .filter_map(|(p, k)| k.then_some(p))
        .collect()
}

/// The inner point of `p` farthest from the segment between its first and last, with its
/// squared distance (−1 without inner points).
fn farthest_from_segment(p: &[(f64, f64)]) -> (usize, f64) {
    let (a, b) = (p[0], p[p.len() - 1]);
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let mut best = (0, -1.0);
    // A while loop: the dev build (opt-level 1) calls `Range::next` out of line, 45
    // instructions an iteration (four times the body).
    let mut i = 0;
    while i + 2 < p.len() {
        i += 1;
        let q = p[i];
        let (ex, ey) = (q.0 - a.0, q.1 - a.1);
        let dot = ex * dx + ey * dy;
        let d2 = if dot <= 0.0 || len2 == 0.0 {
            ex * ex + ey * ey
        } else if dot >= len2 {
            let (fx, fy) = (q.0 - b.0, q.1 - b.1);
            fx * fx + fy * fy
        } else {
            let cross = ex * dy - ey * dx;
            cross * cross / len2
        };
        if d2 > best.1 {
            best = (i, d2);
        }
    }
    best
}

// ---------------------------------------------------------------------------------------
// (a) Per-run top-down trajectories

/// A trajectory's poses in one run, ready to draw.
struct Line<'a> {
    traj: &'a Trajectory,
    color: RGBColor,
    pts: Vec<(f64, f64)>,
}

fn run_figure(scene: &Scene, run: &RunMarker) -> Result<Option<String>> {
    let lines: Vec<Line<'_>> = scene
        .trajectories
        .iter()
        .enumerate()
        .filter(|(_, t)| !super::is_trajectory_view(&t.method))
        .map(|(i, t)| Line {
            traj: t,
            color: method_color(&t.method, i),
            pts: window(t, run.start_ns, run.end_ns, MAX_LINE_POINTS),
        })
        .filter(|l| l.pts.len() >= 2)
        .collect();
    if lines.is_empty() {
        return Ok(None);
    }
    let mut b = Bounds::empty();
    lines
        .iter()
        .flat_map(|l| &l.pts)
        .for_each(|p| b.add(p.0, p.1));
    b.add(run.start.x, run.start.y);
    let ellipse = run_ellipse(run);
    ellipse.iter().flatten().for_each(|p| b.add(p.0, p.1));
    let title = caption(scene, &format!("Run {}: {}", run.id, run.label));
    let svg = render(SIZE, |root| {
        let area = root.titled(&title, title_font()).map_err(plot_err)?;
        let (w, _) = area.dim_in_pixel();
        let (plot, side) = area.split_horizontally(w.saturating_sub(LEGEND_W));
        let mut chart = map_chart(&plot, &b, 0.2)?;
        let mut legend = Vec::new();
        for l in &lines {
            let width = if is_truth(&l.traj.method) { 3 } else { 2 };
            draw_map_line(&mut chart, &l.pts, l.color.stroke_width(width))?;
            legend.push((
                method_legend(run, &l.traj.method),
                Mark::Line(l.color, width),
            ));
        }
        if let Some(e) = ellipse {
            let grey = RGBColor(120, 120, 120);
            chart
                .draw_series(LineSeries::new(e, grey.stroke_width(1)))
                .map_err(plot_err)?;
            legend.push(("2σ end position (eq. 9)".to_string(), Mark::Line(grey, 1)));
        }
        legend.extend(draw_run_markers(&mut chart, scene, run)?);
        draw_side_legend(&side, &legend)
    })?;
    Ok(Some(svg))
}

/// "umbmark — end error 12.3 mm" when the run has that method's error.
fn method_legend(run: &RunMarker, method: &str) -> String {
    match run
        .ends
        .iter()
        .find(|e| e.method == method)
        .and_then(|e| e.error_m)
    {
        Some(err) => format!("{method}: end error {:.1} mm", err * 1e3),
        None => method.to_string(),
    }
}

/// The run's eq. 9 ellipse, centred on the measured end (or the first method's end).
fn run_ellipse(run: &RunMarker) -> Option<Vec<(f64, f64)>> {
    let cov = run.covariance_xy?;
    let centre = run.end_truth.or_else(|| run.ends.first().map(|e| e.end))?;
    let (a, b, angle) = ellipse_2sigma(&cov);
    (a.is_finite() && b.is_finite() && a > 0.0)
        .then(|| ellipse_points(centre.x, centre.y, a, b, angle, 72))
}

/// Start, measured end and each method's end; returns their legend entries.
fn draw_run_markers(
    chart: &mut Chart2<'_, '_>,
    scene: &Scene,
    run: &RunMarker,
) -> Result<Vec<(String, Mark)>> {
    let black = RGBColor(20, 20, 20);
    let mut legend = vec![("start".to_string(), Mark::Ring(black))];
    chart
        .draw_series(std::iter::once(Circle::new(
            (run.start.x, run.start.y),
            7,
            black.stroke_width(2),
        )))
        .map_err(plot_err)?;
    if let Some(e) = run.end_truth {
        chart
            .draw_series(std::iter::once(TriangleMarker::new(
                (e.x, e.y),
                6,
                black.filled(),
            )))
            .map_err(plot_err)?;
        legend.push(("measured end".to_string(), Mark::Triangle(black)));
    }
    for end in &run.ends {
        let color = method_color(&end.method, scene.method_index(&end.method));
        chart
            .draw_series(std::iter::once(Cross::new(
                (end.end.x, end.end.y),
                6,
                color.stroke_width(2),
            )))
            .map_err(plot_err)?;
    }
    if !run.ends.is_empty() {
        legend.push(("odometry end".to_string(), Mark::Cross(black)));
    }
    Ok(legend)
}

// ---------------------------------------------------------------------------------------
// (a″) The segmentation over the whole recording

/// The segmentation map as SVG; None without a trajectory to draw on or anything found.
fn segmentation_figure(scene: &Scene) -> Result<Option<String>> {
    let Some(map) = scene.ground_truth().or_else(|| {
        scene
            .trajectories
            .iter()
            .find(|t| !super::is_trajectory_view(&t.method))
    }) else {
        return Ok(None);
    };
    if scene.runs.is_empty() && scene.stops.is_empty() {
        return Ok(None);
    }
    let all = pieces(map, MAX_LINE_POINTS);
    let runs: Vec<(&RunMarker, Vec<(f64, f64)>)> = scene
        .runs
        .iter()
        .map(|r| (r, window(map, r.start_ns, r.end_ns, MAX_LINE_POINTS)))
        .collect();
    let b = segmentation_bounds(scene, &all);
    let title = caption(
        scene,
        &format!(
            "Segmentation: {} runs, {} stops, {} hand moves",
            scene.runs.len(),
            scene.stops.len(),
            scene.hand_moves.len()
        ),
    );
    let svg = render((1300, 900), |root| {
        let area = root.titled(&title, title_font()).map_err(plot_err)?;
        let (w, _) = area.dim_in_pixel();
        let (plot, side) = area.split_horizontally(w.saturating_sub(LEGEND_W + 30));
        let mut chart = map_chart(&plot, &b, 0.5)?;
        let mut legend = draw_segmentation_runs(&mut chart, &all, &runs)?;
        legend.extend(draw_leg_labels(&mut chart, scene, map)?);
        legend.extend(draw_stops(&mut chart, scene)?);
        legend.extend(draw_hand_moves(&mut chart, scene)?);
        draw_side_legend(&side, &legend)
    })?;
    Ok(Some(svg))
}

/// The colour of a `[r, g, b]` triple.
fn rgb(c: [u8; 3]) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// Near-black of markers and labels.
const INK: RGBColor = RGBColor(20, 20, 20);

/// Bounds of the segmentation map: the trajectory's pieces, the stops and the hand moves.
fn segmentation_bounds(scene: &Scene, all: &[Vec<(f64, f64)>]) -> Bounds {
    let mut b = Bounds::empty();
    all.iter().flatten().for_each(|p| b.add(p.0, p.1));
    for st in &scene.stops {
        if let Some(p) = st.pose {
            b.add(p.x, p.y);
        }
    }
    for h in &scene.hand_moves {
        for p in [h.from, h.to].into_iter().flatten() {
            b.add(p.x, p.y);
        }
    }
    b
}

/// Draws the whole trajectory in grey and each run on it coloured by kind; returns their
/// legend entries (one per kind).
fn draw_segmentation_runs(
    chart: &mut Chart2<'_, '_>,
    all: &[Vec<(f64, f64)>],
    runs: &[(&RunMarker, Vec<(f64, f64)>)],
) -> Result<Vec<(String, Mark)>> {
    let grey = RGBColor(200, 200, 200);
    for p in all {
        draw_map_line(chart, p, grey.stroke_width(1))?;
    }
    let mut legend: Vec<(String, Mark)> = vec![("not in a run".to_string(), Mark::Line(grey, 1))];
    let mut kinds: Vec<&str> = Vec::new();
    for (r, pts) in runs {
        if pts.len() < 2 {
            continue;
        }
        let c = rgb(super::run_rgb(&r.kind));
        draw_map_line(chart, pts, c.stroke_width(3))?;
        if !kinds.contains(&r.kind.as_str()) {
            kinds.push(&r.kind);
            legend.push((format!("run: {}", r.kind), Mark::Line(c, 3)));
        }
    }
    Ok(legend)
}

/// Draws the leg labels "#run.leg" at the legs' middles, one per place: legs that pass the
/// same place (twelve back-and-forth runs on one line, the same corner of nine squares)
/// share one label listing them compactly. Returns the legend entry explaining them.
fn draw_leg_labels(
    chart: &mut Chart2<'_, '_>,
    scene: &Scene,
    map: &Trajectory,
) -> Result<Option<(String, Mark)>> {
    let font = ("sans-serif", 12).into_font().color(&INK);
    let mids: Vec<((f64, f64), (usize, usize))> = scene
        .legs
        .iter()
        .filter_map(|l| {
            let pts = window(map, l.start_ns, l.end_ns, usize::MAX);
            pts.get(pts.len() / 2).map(|&p| (p, (l.run, l.index)))
        })
        .collect();
    let pixels: Vec<(i32, i32)> = mids.iter().map(|(p, _)| chart.backend_coord(p)).collect();
    for (first, legs) in label_places(&pixels, LABEL_PLACE_PX) {
        let listed: Vec<(usize, usize)> = legs.iter().map(|&i| mids[i].1).collect();
        for (k, line) in wrap(&compact_legs(&listed, 6), 28).iter().enumerate() {
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at(mids[first].0)
                        + Text::new(line.clone(), (3, -14 + 13 * k as i32), font.clone()),
                ))
                .map_err(plot_err)?;
        }
    }
    Ok((!scene.legs.is_empty()).then(|| {
        (
            "#r.l: run r, leg l (as in `odocal segment`)".to_string(),
            Mark::Line(RGBColor(255, 255, 255), 1),
        )
    }))
}

/// Draws every stop as a black dot; returns their legend entry.
fn draw_stops(chart: &mut Chart2<'_, '_>, scene: &Scene) -> Result<Option<(String, Mark)>> {
    let stops: Vec<(f64, f64)> = scene
        .stops
        .iter()
        .filter_map(|s| s.pose.map(|p| (p.x, p.y)))
        .collect();
    chart
        .draw_series(stops.iter().map(|&p| Circle::new(p, 3, INK.filled())))
        .map_err(plot_err)?;
    Ok((!stops.is_empty()).then(|| (format!("stop ({})", stops.len()), Mark::Dot(INK))))
}

/// Draws every hand move as a ring at its start and an arrow to its end, labelled once per
/// place with its shift and turn; returns their legend entry.
fn draw_hand_moves(chart: &mut Chart2<'_, '_>, scene: &Scene) -> Result<Option<(String, Mark)>> {
    let magenta = rgb(super::HAND_MOVE_RGB);
    let mut hands = 0;
    // Every drawn hand move's start (pixel, data) and label; labelled once per place.
    let mut hand_labels: Vec<(HandLabelAt, String)> = Vec::new();
    for h in &scene.hand_moves {
        let (Some(a), to) = (h.from, h.to) else {
            continue;
        };
        let bpt = to.unwrap_or(a);
        hands += 1;
        chart
            .draw_series(std::iter::once(Circle::new(
                (a.x, a.y),
                8,
                magenta.stroke_width(2),
            )))
            .map_err(plot_err)?;
        if (bpt.x - a.x).hypot(bpt.y - a.y) > 1e-3 {
            chart
                .draw_series(arrow((a.x, a.y), (bpt.x, bpt.y), magenta))
                .map_err(plot_err)?;
        }
        let label = match h.shift_m {
            Some(d) => format!("hand {d:.2} m, {:.0}°", h.turn_rad.to_degrees()),
            None => format!("hand {:.0}°", h.turn_rad.to_degrees()),
        };
        hand_labels.push(((chart.backend_coord(&(a.x, a.y)), (a.x, a.y)), label));
    }
    let pixels: Vec<(i32, i32)> = hand_labels.iter().map(|h| h.0 .0).collect();
    for (first, members) in label_places(&pixels, LABEL_PLACE_PX) {
        let label = match members.len() {
            1 => hand_labels[first].1.clone(),
            n => format!("{} (+{} more here)", hand_labels[first].1, n - 1),
        };
        chart
            .draw_series(std::iter::once(
                EmptyElement::at(hand_labels[first].0 .1)
                    + Text::new(
                        label,
                        (10, 4),
                        ("sans-serif", 13).into_font().color(&magenta),
                    ),
            ))
            .map_err(plot_err)?;
    }
    Ok((hands > 0).then(|| (format!("hand move ({hands})"), Mark::Ring(magenta))))
}

/// An arrow from `a` to `b` (shaft and a two-stroke head) as path elements, in data
/// coordinates.
fn arrow(a: (f64, f64), b: (f64, f64), c: RGBColor) -> Vec<PathElement<(f64, f64)>> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = dx.hypot(dy);
    let head = 0.25 * len.clamp(0.05, 1.0);
    let ang = dy.atan2(dx);
    let wing = |s: f64| {
        let t = ang + std::f64::consts::PI + s * 0.45;
        (b.0 + head * t.cos(), b.1 + head * t.sin())
    };
    vec![
        PathElement::new(vec![a, b], c.stroke_width(2)),
        PathElement::new(vec![wing(-1.0), b, wing(1.0)], c.stroke_width(2)),
    ]
}

// ---------------------------------------------------------------------------------------
// (a′) The trajectory method over the whole recording

/// Finite stretches of a trajectory (split at non-finite poses), each decimated to at most
/// `max` vertices.
fn pieces(t: &Trajectory, max: usize) -> Vec<Vec<(f64, f64)>> {
    let n = t.x.len().min(t.y.len());
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for i in 0..n {
        if t.x[i].is_finite() && t.y[i].is_finite() {
            if let Some(last) = out.last_mut() {
                last.push((t.x[i], t.y[i]));
            }
        } else if out.last().is_some_and(|l| !l.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|p| p.len() >= 2);
    let total: usize = out.iter().map(Vec::len).sum();
    let step = total.div_ceil(max.max(2)).max(1);
    for p in &mut out {
        let last = *p.last().unwrap_or(&(0.0, 0.0));
        let mut d: Vec<(f64, f64)> = p.iter().copied().step_by(step).collect();
        if d.last() != Some(&last) {
            d.push(last);
        }
        *p = d;
    }
    out
}

/// (legend label, colour, stroke width, finite stretches).
type PathLine = (String, RGBColor, u32, Vec<Vec<(f64, f64)>>);

fn trajectory_method_figure(scene: &Scene) -> Result<Option<String>> {
    let before = scene
        .trajectories
        .iter()
        .position(|t| t.method == super::ODOMETRY_BEFORE);
    let after = scene
        .trajectories
        .iter()
        .position(|t| t.method == super::ODOMETRY_AFTER);
    if before.is_none() && after.is_none() {
        return Ok(None);
    }
    let reference = scene
        .trajectories
        .iter()
        .position(|t| t.method == super::REFERENCE)
        .or_else(|| scene.trajectories.iter().position(|t| is_truth(&t.method)));
    let lines: Vec<PathLine> = [reference, before, after]
        .into_iter()
        .flatten()
        .map(|i| {
            let t = &scene.trajectories[i];
            let label = match t.method.as_str() {
                super::ODOMETRY_BEFORE => "odometry before (nominal)".to_string(),
                super::ODOMETRY_AFTER => "odometry after (fitted)".to_string(),
                m => format!("{m} (pose reference)"),
            };
            let width = if i == reference.unwrap_or(usize::MAX) {
                3
            } else {
                2
            };
            (
                label,
                method_color(&t.method, i),
                width,
                pieces(t, MAX_LINE_POINTS),
            )
        })
        .collect();
    let mut b = Bounds::empty();
    lines
        .iter()
        .flat_map(|l| l.3.iter().flatten())
        .for_each(|p| b.add(p.0, p.1));
    let title = caption(
        scene,
        "Trajectory method: sensor path, odometry before and after (restarted after hand moves and gaps)",
    );
    let svg = render(SIZE, |root| {
        let area = root.titled(&title, title_font()).map_err(plot_err)?;
        let (w, _) = area.dim_in_pixel();
        let (plot, side) = area.split_horizontally(w.saturating_sub(LEGEND_W));
        let mut chart = map_chart(&plot, &b, 0.2)?;
        let mut legend = Vec::new();
        for (label, color, width, ps) in &lines {
            for p in ps {
                draw_map_line(&mut chart, p, color.stroke_width(*width))?;
            }
            legend.push((label.clone(), Mark::Line(*color, *width)));
        }
        draw_side_legend(&side, &legend)
    })?;
    Ok(Some(svg))
}

/// The residual panels: (axis label, values in display units).
fn residual_panels(r: &super::Residuals) -> [(&'static str, Vec<f64>); 3] {
    [
        ("x residual [mm]", r.x_m.iter().map(|v| v * 1e3).collect()),
        ("y residual [mm]", r.y_m.iter().map(|v| v * 1e3).collect()),
        (
            "θ residual [deg]",
            r.theta_rad.iter().map(|v| v.to_degrees()).collect(),
        ),
    ]
}

/// The effective wheelbase against the turn rate (the gyro method's skid-steer curve): one
/// dot with its 95 % bar per bin, the nominal wheelbase dashed, the best single one solid.
fn slip_figure(scene: &Scene) -> Result<Option<String>> {
    let Some(c) = scene
        .slip
        .as_ref()
        .filter(|c| !c.turn_rate_radps.is_empty())
    else {
        return Ok(None);
    };
    let mut b = Bounds::empty();
    for (k, &w) in c.turn_rate_radps.iter().enumerate() {
        b.add(w, c.ci95[k][0]);
        b.add(w, c.ci95[k][1]);
    }
    b.add(0.0, c.nominal_m);
    b.add(0.0, c.best_m);
    let (xr, yr) = b.padded(0.08, 1e-3);
    let x_end = xr.end;
    let title = caption(
        scene,
        "Effective wheelbase by turn rate (gyro against wheels)",
    );
    let svg = render(SIZE, |root| {
        let area = root.titled(&title, title_font()).map_err(plot_err)?;
        let (fx, fy) = (
            tick_format(xr.end - xr.start),
            tick_format(yr.end - yr.start),
        );
        let mut chart = chart(&area, 0.0..x_end, yr, None)?;
        mesh(
            &mut chart,
            "turn rate (gyro) [rad/s]",
            "effective wheelbase [m]",
            &fx,
            &fy,
        )?;
        draw_slip_series(&mut chart, c, x_end)?;
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .label_font(("sans-serif", 15))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(plot_err)?;
        Ok(())
    })?;
    Ok(Some(svg))
}

/// Draws the slip curve's series, labelled: the nominal wheelbase dashed, the best single one
/// solid, each bin's estimate as a dot with its 95 % bar.
fn draw_slip_series(chart: &mut Chart2<'_, '_>, c: &super::SlipCurve, x_end: f64) -> Result<()> {
    let blue = GROUP_COLORS[0];
    chart
        .draw_series(DashedLineSeries::new(
            [(0.0, c.nominal_m), (x_end, c.nominal_m)],
            8,
            5,
            BLACK.stroke_width(1),
        ))
        .map_err(plot_err)?
        .label(format!("nominal {:.4} m", c.nominal_m))
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
    chart
        .draw_series(LineSeries::new(
            [(0.0, c.best_m), (x_end, c.best_m)],
            RGBColor(214, 39, 40).stroke_width(2),
        ))
        .map_err(plot_err)?
        .label(format!("best single value {:.4} m", c.best_m))
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RGBColor(214, 39, 40)));
    chart
        .draw_series(
            c.turn_rate_radps
                .iter()
                .zip(&c.ci95)
                .map(|(&w, ci)| PathElement::new([(w, ci[0]), (w, ci[1])], blue.stroke_width(2))),
        )
        .map_err(plot_err)?;
    chart
        .draw_series(
            c.turn_rate_radps
                .iter()
                .zip(&c.wheelbase_m)
                .map(|(&w, &m)| Circle::new((w, m), 4, blue.filled())),
        )
        .map_err(plot_err)?
        .label("bin estimate, 95 % interval")
        .legend(move |(x, y)| Circle::new((x + 10, y), 4, blue.filled()));
    Ok(())
}

fn residuals_figure(scene: &Scene) -> Result<Option<String>> {
    let Some(r) = scene
        .trajectory_residuals
        .as_ref()
        .filter(|r| !r.is_empty())
    else {
        return Ok(None);
    };
    let n = r.len().min(r.inlier.len());
    let t0 = r.t_ns[0];
    let ts: Vec<f64> = r.t_ns[..n]
        .iter()
        .map(|&t| (t - t0) as f64 * 1e-9)
        .collect();
    let rejected = r.inlier[..n].iter().filter(|&&k| !k).count();
    let title = caption(
        scene,
        &format!(
            "Trajectory method residuals: {} intervals, {} used, {rejected} rejected",
            n,
            n - rejected
        ),
    );
    let panels = residual_panels(r);
    let (blue, red) = (GROUP_COLORS[0], RED_REJECTED);
    let svg = render((1150, 900), |root| {
        let area = root.titled(&title, title_font()).map_err(plot_err)?;
        let (w, _) = area.dim_in_pixel();
        let (plots, side) = area.split_horizontally(w.saturating_sub(LEGEND_W));
        let rows = plots.split_evenly((3, 1));
        for (row, (label, v)) in rows.iter().zip(&panels) {
            residual_panel(row, label, &v[..n], &ts, &r.inlier[..n])?;
        }
        draw_side_legend(
            &side,
            &[
                (format!("used ({})", n - rejected), Mark::Dot(blue)),
                (format!("rejected ({rejected})"), Mark::Cross(red)),
            ],
        )
    })?;
    Ok(Some(svg))
}

/// The colour of rejected intervals.
const RED_REJECTED: RGBColor = RGBColor(214, 39, 40);

/// Draws one residual component against time `ts` (s) on `row`: the intervals used as blue
/// dots, the rejected ones as red crosses.
fn residual_panel(
    row: &Area<'_>,
    label: &str,
    v: &[f64],
    ts: &[f64],
    inlier: &[bool],
) -> Result<()> {
    let (blue, red) = (GROUP_COLORS[0], RED_REJECTED);
    let n = v.len();
    let t_end = ts.iter().copied().fold(0.0_f64, f64::max).max(1e-3);
    let mut b = Bounds::empty();
    v.iter().for_each(|&y| b.add(0.0, y));
    b.add(0.0, 0.0);
    let (_, yr) = b.padded(0.08, 1e-3);
    let fy = tick_format(yr.end - yr.start);
    let fx = tick_format(t_end);
    let mut chart = chart(row, 0.0..t_end * 1.01, yr, None)?;
    mesh(
        &mut chart,
        "time since the first interval [s]",
        label,
        &fx,
        &fy,
    )?;
    chart
        .draw_series(
            (0..n)
                .filter(|&k| inlier[k] && v[k].is_finite())
                .map(|k| Circle::new((ts[k], v[k]), 2, blue.mix(0.7).filled())),
        )
        .map_err(plot_err)?;
    chart
        .draw_series(
            (0..n)
                .filter(|&k| !inlier[k] && v[k].is_finite())
                .map(|k| Cross::new((ts[k], v[k]), 4, red.stroke_width(2))),
        )
        .map_err(plot_err)?;
    Ok(())
}

// ---------------------------------------------------------------------------------------
// (b) Final errors per method

/// (method, per run: (kind group, error in mm)) in order of first appearance.
fn final_errors(scene: &Scene) -> Vec<(String, Vec<(usize, f64)>)> {
    let mut out: Vec<(String, Vec<(usize, f64)>)> = Vec::new();
    for run in &scene.runs {
        for end in &run.ends {
            let Some(e) = end.error_m.filter(|e| e.is_finite()) else {
                continue;
            };
            let slot = match out.iter().position(|(m, _)| *m == end.method) {
                Some(i) => i,
                None => {
                    out.push((end.method.clone(), Vec::new()));
                    out.len() - 1
                }
            };
            out[slot].1.push((kind_group(&run.kind), e * 1e3));
        }
    }
    out
}

/// Mean and sample standard deviation (0 for fewer than two values).
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (mean, 0.0);
    }
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// Horizontal offset of a direction group's points within a method's slot.
fn group_offset(g: usize) -> f64 {
    [-0.22, -0.1, -0.16][g.min(2)]
}

fn final_errors_figure(scene: &Scene) -> Result<Option<String>> {
    let data = final_errors(scene);
    if data.is_empty() {
        return Ok(None);
    }
    let stats: Vec<(f64, f64)> = data
        .iter()
        .map(|(_, v)| mean_sd(&v.iter().map(|p| p.1).collect::<Vec<_>>()))
        .collect();
    let top = data
        .iter()
        .flat_map(|(_, v)| v.iter().map(|p| p.1))
        .chain(stats.iter().map(|(m, s)| m + s))
        .fold(0.0_f64, f64::max);
    let n = data.len();
    let names: Vec<String> = data.iter().map(|(m, _)| m.clone()).collect();
    let title = caption(scene, "Final position error per method");
    let svg = render((1000, 620), |root| {
        let area = root.titled(&title, title_font()).map_err(plot_err)?;
        let (w, _) = area.dim_in_pixel();
        let (plot, side) = area.split_horizontally(w.saturating_sub(LEGEND_W - 40));
        let y_max = (top * 1.15).max(1.0);
        let fx = |v: &f64| category_label(&names, *v);
        let fy = tick_format(y_max);
        let mut chart = chart(&plot, -0.5..n as f64 - 0.5, 0.0..y_max, None)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n + 1)
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .x_desc("method")
            .y_desc("final position error [mm]")
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .light_line_style(RGBColor(242, 242, 242))
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()
            .map_err(plot_err)?;
        let mut legend = draw_error_groups(&mut chart, &data)?;
        draw_mean_sd(&mut chart, &stats)?;
        legend.push((
            "mean ± sd over runs".to_string(),
            Mark::Line(RGBColor(20, 20, 20), 2),
        ));
        draw_side_legend(&side, &legend)
    })?;
    Ok(Some(svg))
}

/// Draws every run's final error as a dot in its method's slot, coloured and offset by
/// direction group; returns the groups' legend entries.
fn draw_error_groups(
    chart: &mut Chart2<'_, '_>,
    data: &[(String, Vec<(usize, f64)>)],
) -> Result<Vec<(String, Mark)>> {
    let mut legend = Vec::new();
    for g in 0..3 {
        let pts: Vec<(f64, f64)> = data
            .iter()
            .enumerate()
            .flat_map(|(i, (_, v))| {
                v.iter()
                    .filter(move |p| p.0 == g)
                    .map(move |p| (i as f64 + group_offset(g), p.1))
            })
            .collect();
        if pts.is_empty() {
            continue;
        }
        let color = GROUP_COLORS[g];
        chart
            .draw_series(
                pts.into_iter()
                    .map(|p| Circle::new(p, 5, color.mix(0.8).filled())),
            )
            .map_err(plot_err)?;
        legend.push((GROUP_NAMES[g].to_string(), Mark::Dot(color)));
    }
    Ok(legend)
}

fn category_label(names: &[String], v: f64) -> String {
    let i = v.round();
    if (v - i).abs() > 1e-6 || i < 0.0 {
        return String::new();
    }
    names.get(i as usize).cloned().unwrap_or_default()
}

/// Mean tick with ± sd whiskers right of each category's points, the values written above.
fn draw_mean_sd(chart: &mut Chart2<'_, '_>, stats: &[(f64, f64)]) -> Result<()> {
    let black = RGBColor(20, 20, 20);
    for (i, &(m, s)) in stats.iter().enumerate() {
        let x = i as f64 + 0.12;
        let segs = [
            vec![(x - 0.1, m), (x + 0.1, m)],
            vec![(x, m - s), (x, m + s)],
            vec![(x - 0.05, m - s), (x + 0.05, m - s)],
            vec![(x - 0.05, m + s), (x + 0.05, m + s)],
        ];
        chart
            .draw_series(
                segs.into_iter()
                    .map(|pts| PathElement::new(pts, black.stroke_width(2))),
            )
            .map_err(plot_err)?;
        let style = ("sans-serif", 14)
            .into_font()
            .color(&black)
            .pos(Pos::new(HPos::Center, VPos::Bottom));
        chart
            .draw_series(std::iter::once(
                EmptyElement::at((x, m + s))
                    + Text::new(format!("{m:.1} ± {s:.1} mm"), (0, -6), style),
            ))
            .map_err(plot_err)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// (c) Non-systematic spread of the back-and-forth end errors

fn spread_figure(scene: &Scene) -> Result<Option<String>> {
    let e: Vec<Pose2> = scene
        .back_and_forth_errors
        .iter()
        .copied()
        .filter(|p| p.x.is_finite() && p.y.is_finite() && p.theta.is_finite())
        .collect();
    if e.is_empty() {
        return Ok(None);
    }
    let title = caption(
        scene,
        &format!(
            "Back-and-forth end errors (n = {}): non-systematic spread",
            e.len()
        ),
    );
    let svg = render((1400, 640), |root| {
        let area = root.titled(&title, title_font()).map_err(plot_err)?;
        let (left, right) = area.split_horizontally(620);
        let (legend, hist) = right.split_horizontally(LEGEND_W);
        spread_scatter(&left, &legend, &e)?;
        theta_histogram(&hist, &e)
    })?;
    Ok(Some(svg))
}

/// Sample covariance of (x, y) in mm² (None for fewer than three points).
fn sample_cov_mm(e: &[Pose2]) -> Option<[[f64; 2]; 2]> {
    if e.len() < 3 {
        return None;
    }
    let n = e.len() as f64;
    let (mx, my) = (
        e.iter().map(|p| p.x).sum::<f64>() / n * 1e3,
        e.iter().map(|p| p.y).sum::<f64>() / n * 1e3,
    );
    let (mut xx, mut xy, mut yy) = (0.0, 0.0, 0.0);
    for p in e {
        let (dx, dy) = (p.x * 1e3 - mx, p.y * 1e3 - my);
        xx += dx * dx;
        xy += dx * dy;
        yy += dy * dy;
    }
    let k = 1.0 / (n - 1.0);
    Some([[xx * k, xy * k], [xy * k, yy * k]])
}

fn spread_scatter(area: &Area<'_>, legend_area: &Area<'_>, e: &[Pose2]) -> Result<()> {
    let pts: Vec<(f64, f64)> = e.iter().map(|p| (p.x * 1e3, p.y * 1e3)).collect();
    let n = pts.len() as f64;
    let mean = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let ellipse = sample_cov_mm(e).map(|c| {
        let (a, b, ang) = ellipse_2sigma(&c);
        ellipse_points(mean.0, mean.1, a, b, ang, 72)
    });
    let mut b = Bounds::empty();
    pts.iter().for_each(|p| b.add(p.0, p.1));
    b.add(0.0, 0.0);
    ellipse.iter().flatten().for_each(|p| b.add(p.0, p.1));
    let (xr, yr) = b.equal_scale(plot_pixels(area), 0.06, 1.0);
    let (fx, fy) = (
        tick_format(xr.end - xr.start),
        tick_format(yr.end - yr.start),
    );
    let mut chart = chart(area, xr, yr, Some("position error, equal axes"))?;
    mesh(&mut chart, "x error [mm]", "y error [mm]", &fx, &fy)?;
    let (blue, black, red) = (GROUP_COLORS[0], RGBColor(20, 20, 20), RGBColor(214, 39, 40));
    let mut legend = Vec::new();
    if let Some(el) = ellipse {
        chart
            .draw_series(LineSeries::new(el, red.stroke_width(2)))
            .map_err(plot_err)?;
        legend.push(("2σ ellipse of the sample".to_string(), Mark::Line(red, 2)));
    }
    chart
        .draw_series(
            pts.iter()
                .map(|&p| Circle::new(p, 4, blue.mix(0.75).filled())),
        )
        .map_err(plot_err)?;
    legend.insert(
        0,
        ("end error (true − odometry)".to_string(), Mark::Dot(blue)),
    );
    chart
        .draw_series(std::iter::once(Cross::new(mean, 8, black.stroke_width(2))))
        .map_err(plot_err)?;
    legend.insert(
        1,
        (
            format!("mean ({:.1}, {:.1}) mm", mean.0, mean.1),
            Mark::Cross(black),
        ),
    );
    chart
        .draw_series(std::iter::once(Circle::new(
            (0.0, 0.0),
            6,
            black.stroke_width(1),
        )))
        .map_err(plot_err)?;
    legend.push(("zero error".to_string(), Mark::Ring(black)));
    draw_side_legend(legend_area, &legend)
}

/// Histogram bin counts of `v` over [lo, hi) with `bins` bins (the maximum lands in the last).
pub fn histogram(v: &[f64], lo: f64, hi: f64, bins: usize) -> Vec<usize> {
    let mut counts = vec![0; bins.max(1)];
    let w = (hi - lo) / counts.len() as f64;
    for &x in v {
        if w > 0.0 && x.is_finite() {
            let i = ((x - lo) / w).floor().max(0.0) as usize;
            let last = counts.len() - 1;
            counts[i.min(last)] += 1;
        } else {
            counts[0] += 1;
        }
    }
    counts
}

fn theta_histogram(area: &Area<'_>, e: &[Pose2]) -> Result<()> {
    let deg: Vec<f64> = e
        .iter()
        .map(|p| crate::model::odometry::wrap_angle(p.theta).to_degrees())
        .collect();
    let mut b = Bounds::empty();
    deg.iter().for_each(|&d| b.add(d, 0.0));
    let (xr, _) = b.padded(0.05, 0.2);
    let bins = (deg.len() as f64).sqrt().ceil().clamp(5.0, 20.0) as usize;
    let counts = histogram(&deg, xr.start, xr.end, bins);
    let width = (xr.end - xr.start) / bins as f64;
    let top = counts.iter().copied().max().unwrap_or(1) as f64;
    let (mean, sd) = mean_sd(&deg);
    let head = format!("heading error: mean {mean:.3}°, sd {sd:.3}°");
    let mut chart = chart(area, xr.clone(), 0.0..top * 1.15, Some(&head))?;
    let fx = tick_format(xr.end - xr.start);
    let fy = |v: &f64| {
        if (v - v.round()).abs() < 1e-9 {
            format!("{v:.0}")
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_desc("θ error [deg]")
        .y_desc("number of runs")
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(RGBColor(242, 242, 242))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()
        .map_err(plot_err)?;
    let blue = GROUP_COLORS[0];
    chart
        .draw_series(
            counts
                .iter()
                .enumerate()
                .filter(|(_, &c)| c > 0)
                .map(|(i, &c)| {
                    let x0 = xr.start + i as f64 * width;
                    Rectangle::new(
                        [(x0, 0.0), (x0 + width * 0.97, c as f64)],
                        blue.mix(0.55).filled(),
                    )
                }),
        )
        .map_err(plot_err)?;
    // A rug of the individual values.
    chart
        .draw_series(
            deg.iter()
                .map(|&d| PathElement::new(vec![(d, 0.0), (d, top * 0.06)], RGBColor(20, 20, 20))),
        )
        .map_err(plot_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_scale_has_same_units_per_pixel() {
        let mut b = Bounds::empty();
        b.add(0.0, 0.0);
        b.add(4.0, 1.0);
        let (x, y) = b.equal_scale((800, 400), 0.05, 0.1);
        let sx = (x.end - x.start) / 800.0;
        let sy = (y.end - y.start) / 400.0;
        assert!((sx - sy).abs() < 1e-12);
        assert!(x.start < 0.0 && x.end > 4.0 && y.start < 0.0 && y.end > 1.0);
    }

    #[test]
    fn ellipse_is_closed_and_sized() {
        let (a, b, ang) = ellipse_2sigma(&[[4.0, 0.0], [0.0, 1.0]]);
        assert!((a - 4.0).abs() < 1e-12 && (b - 2.0).abs() < 1e-12 && ang.abs() < 1e-12);
        let pts = ellipse_points(1.0, 2.0, a, b, ang, 36);
        assert_eq!(pts.len(), 37);
        assert!((pts[0].0 - 5.0).abs() < 1e-12 && (pts[0].1 - 2.0).abs() < 1e-12);
        assert!((pts[36].0 - pts[0].0).abs() < 1e-9);
    }

    #[test]
    fn histogram_counts_everything() {
        let c = histogram(&[0.0, 0.5, 0.99, 1.0, 2.0], 0.0, 2.0, 2);
        assert_eq!(c, vec![3, 2]);
    }

    #[test]
    fn mean_sd_sample() {
        let (m, s) = mean_sd(&[1.0, 2.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-12 && (s - 1.0).abs() < 1e-12);
        assert_eq!(mean_sd(&[5.0]), (5.0, 0.0));
    }

    #[test]
    fn pixel_map_is_plotters_backend_coord() {
        let mut svg = String::new();
        let root = SVGBackend::with_string(&mut svg, (1300, 900)).into_drawing_area();
        let b = Bounds {
            x0: -3.7,
            x1: 11.2,
            y0: -0.4,
            y1: 5.9,
        };
        let chart = map_chart(&root, &b, 0.5).unwrap();
        let map = pixel_map(&chart);
        let mut v = 0.123_f64;
        for _ in 0..20_000 {
            // Points inside and outside the ranges, on no particular grid.
            v = (v * 7.77 + 0.31).fract();
            let p = (-10.0 + 30.0 * v, -8.0 + 20.0 * (v * 13.1).fract());
            assert_eq!(map(&p), chart.backend_coord(&p), "{p:?}");
        }
    }

    #[test]
    fn thinning_keeps_shape_within_tolerance() {
        // A square's back-and-forth with noise of a tenth of a pixel, a spot turn (many
        // samples on one pixel), a reversal on a line, and a circle.
        let mut pts = Vec::new();
        for i in 0..=1000 {
            pts.push((i as f64 * 0.3, 0.05 * ((i * 7) % 5) as f64 / 5.0));
        }
        pts.extend(std::iter::repeat_n((300.0, 0.0), 50));
        for i in 0..=500 {
            pts.push((300.0 - i as f64 * 0.4, 0.0));
        }
        for i in 0..=2000 {
            let a = i as f64 * std::f64::consts::TAU / 2000.0;
            pts.push((100.0 + 80.0 * a.cos(), 100.0 + 80.0 * a.sin()));
        }
        let px = |p: &(f64, f64)| (p.0.round() as i32, p.1.round() as i32);
        let kept = thin_to_pixels(&pts, px, 0.5);
        assert!(
            kept.len() < pts.len() / 10,
            "{} of {}",
            kept.len(),
            pts.len()
        );
        assert_eq!(px(&kept[0]), px(&pts[0]));
        assert_eq!(px(kept.last().unwrap()), px(pts.last().unwrap()));
        // The reversal's far end (x = 300 px) is kept.
        assert!(kept.iter().any(|p| px(p) == (300, 0)));
        // Every original point's pixel within 0.5 px of the kept polyline (plus rounding).
        let f = |p: &(f64, f64)| {
            let q = px(p);
            (f64::from(q.0), f64::from(q.1))
        };
        let k: Vec<(f64, f64)> = kept.iter().map(f).collect();
        for p in &pts {
            let d2 = k
                .windows(2)
                .map(|w| farthest_from_segment(&[w[0], f(p), w[1]]).1)
                .fold(f64::INFINITY, f64::min);
            assert!(d2 <= 0.25 + 1e-9, "{p:?} is {} px off", d2.sqrt());
        }
        // Kept points are original points, in order.
        let mut j = 0;
        for q in &kept {
            while pts[j] != *q {
                j += 1;
            }
        }
    }

    #[test]
    fn window_decimates_and_keeps_last() {
        let t = Trajectory {
            method: "x".into(),
            t_ns: (0..10_000).collect(),
            x: (0..10_000).map(f64::from).collect(),
            y: vec![0.0; 10_000],
            yaw: vec![0.0; 10_000],
            run: vec![],
            leg: vec![],
        };
        let w = window(&t, 100, 9_999, 1000);
        assert!(w.len() <= 1001, "{}", w.len());
        assert_eq!(w.first().unwrap().0, 100.0);
        assert_eq!(w.last().unwrap().0, 9_999.0);
    }

    #[test]
    fn slip_figure_draws_one_dot_and_bar_per_bin() {
        let scene = Scene {
            slip: Some(super::super::SlipCurve {
                turn_rate_radps: vec![0.2, 0.5, 0.9],
                wheelbase_m: vec![0.50, 0.55, 0.62],
                ci95: vec![[0.49, 0.51], [0.54, 0.56], [0.60, 0.64]],
                nominal_m: 0.385,
                best_m: 0.55,
            }),
            ..Default::default()
        };
        let svg = slip_figure(&scene).unwrap().unwrap();
        assert_eq!(
            svg.matches("<circle").count(),
            3 + 1,
            "3 bins and the legend"
        );
        assert!(svg.contains("best single value 0.5500 m"));
        assert!(slip_figure(&Scene::default()).unwrap().is_none());
    }

    #[test]
    fn residuals_figure_marks_rejected_intervals_distinctly() {
        let n = 40;
        let mut r = super::super::Residuals {
            t_ns: (0..n).map(|k| k * 500_000_000).collect(),
            x_m: (0..n).map(|k| 1e-3 * (k as f64 * 0.7).sin()).collect(),
            y_m: (0..n).map(|k| 1e-3 * (k as f64 * 1.3).cos()).collect(),
            theta_rad: (0..n).map(|k| 1e-3 * (k as f64 * 0.4).sin()).collect(),
            inlier: vec![true; n as usize],
        };
        let count = |r: &super::super::Residuals| {
            let scene = Scene {
                trajectory_residuals: Some(r.clone()),
                ..Default::default()
            };
            let svg = residuals_figure(&scene).unwrap().unwrap();
            (
                svg.matches("<circle").count(),
                svg.matches("<line").count(),
                svg,
            )
        };
        let (c0, l0, _) = count(&r);
        assert_eq!(
            c0,
            3 * 40 + 1,
            "one dot per interval per panel, one in the legend"
        );
        r.inlier[3] = false;
        r.inlier[17] = false;
        let (c2, l2, svg) = count(&r);
        assert_eq!(c2, 3 * 38 + 1);
        // Each rejected interval is a cross (two strokes) in each of the three panels.
        assert_eq!(l2 - l0, 2 * 2 * 3, "crosses");
        assert!(svg.contains("used (38)") && svg.contains("rejected (2)"));
        assert!(svg.contains("40 intervals, 38 used, 2 rejected"));
    }

    #[test]
    fn leg_labels_compact_by_place() {
        // Six back-and-forth runs (leg 1 out, leg 3 back) on one line, and a square's corner.
        let legs = [(1, 1), (2, 1), (3, 1), (4, 1), (6, 1), (1, 3), (2, 3)];
        assert_eq!(compact_legs(&legs, 6), "#1–4.1, #6.1, #1–2.3");
        assert_eq!(compact_legs(&legs, 2), "#1–4.1, #6.1 +1 more");
        assert_eq!(compact_legs(&[(7, 2)], 6), "#7.2");
        let px = [(0, 0), (10, 10), (100, 0), (30, 25), (100, 39)];
        assert_eq!(
            label_places(&px, 40),
            vec![(0, vec![0, 1, 3]), (2, vec![2, 4])]
        );
        assert_eq!(
            short_recording("/data/robot/a.mcap, /data/b.bag, c.db3"),
            "a.mcap, b.bag + 1 more"
        );
        assert_eq!(short_recording("/x/y/session.mcap"), "session.mcap");
    }

    #[test]
    fn category_labels_only_at_integers() {
        let names = vec!["a".to_string(), "b".to_string()];
        assert_eq!(category_label(&names, 1.0), "b");
        assert_eq!(category_label(&names, 0.5), "");
        assert_eq!(category_label(&names, -1.0), "");
    }
}
