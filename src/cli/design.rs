//! `odocal design`: the paper's §3.4 and §4 as a tool (math.md §5). Per-leg error budget over
//! side lengths (Fig. 3, 4, 8), Monte Carlo calibration on squares of several sides evaluated on
//! a reference square with t-tests (Fig. 5, Table 1), and a recommended side length.

use super::Outcome;
pub use crate::api::design::{build_report, DesignOptions, Report};
use crate::design::{self, LegError, McResult};
use anyhow::Context;
use std::path::{Path, PathBuf};

/// `odocal design`'s arguments: the report's options, and where it goes.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    #[command(flatten)]
    pub options: DesignOptions,
    /// Print JSON to stdout instead of the human report.
    #[arg(long, help_heading = "Output")]
    pub json: bool,
    /// Write SVG figures (fig3_leg_error.svg, fig4_relative_size.svg, fig5_monte_carlo.svg)
    /// into this directory.
    #[arg(long, help_heading = "Output")]
    pub plot: Option<PathBuf>,
}

pub fn run(args: &Args) -> anyhow::Result<Outcome> {
    let (report, mc) = build_report(&args.options)?;
    if let Some(dir) = &args.plot {
        write_plots(dir, &report, mc.as_ref())
            .with_context(|| format!("writing plots to {}", dir.display()))?;
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        out!("{}", human(&report));
        if let Some(dir) = &args.plot {
            outln!("\nFigures written to {}", dir.display());
        }
    }
    Ok(Outcome::Clean)
}

fn opt(v: Option<f64>, prec: usize) -> String {
    v.map_or("—".into(), |v| format!("{v:.prec$}"))
}

/// Human-readable report with aligned tables.
pub fn human(r: &Report) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    write_leg_budget(&mut s, r);
    if let Some(c) = &r.monte_carlo_config {
        write_monte_carlo(&mut s, r, c);
    }
    if let Some(rec) = &r.recommendation {
        let _ = writeln!(
            s,
            "\nRecommended side: {} m\n  rule: {}\n  {}",
            opt(rec.side_m, 2),
            rec.rule,
            rec.note
        );
    }
    s
}

/// Writes the per-leg error budget table (and the design rule's side) into `s`.
fn write_leg_budget(s: &mut String, r: &Report) {
    use std::fmt::Write;
    let _ = writeln!(
        s,
        "Per-leg orientation error (math.md §5.1–5.2): E_b {}, E_d {}, k_r {:e}, k_l {:e}, b_n {} m",
        r.leg_factors.e_b, r.leg_factors.e_d, r.noise.k_r, r.noise.k_l, r.geometry.wheelbase_m
    );
    let _ = writeln!(
        s,
        "{:>8}  {:>10}  {:>10}  {:>10}  {:>8}",
        "side m", "|θsys| °", "1σ °", "total °", "ρ"
    );
    for l in &r.legs {
        let _ = writeln!(
            s,
            "{:>8.2}  {:>10.3}  {:>10.3}  {:>10.3}  {:>8.3}",
            l.side_m, l.systematic_deg, l.nonsystematic_sd_deg, l.total_deg, l.relative_size
        );
    }
    if let (Some(t), Some(l)) = (r.target_ratio, r.design_rule_side_m) {
        let _ = writeln!(s, "Design rule: ρ ≥ {t} needs a side ≥ {l:.2} m");
    }
}

/// Writes the Monte Carlo settings and table into `s`.
fn write_monte_carlo(s: &mut String, r: &Report, c: &crate::design::McConfig) {
    use std::fmt::Write;
    let _ = writeln!(
        s,
        "\nMonte Carlo (math.md §5.3): true E_b {}, E_d {}; {} + {} {:?} calibration runs per repetition, \
         {} repetitions; evaluation: {} m CCW square ({}); t-tests vs {} m ({} odometry steps)",
        c.truth.e_b,
        c.truth.e_d,
        c.runs_per_direction,
        c.runs_per_direction,
        c.method,
        c.reps,
        c.eval_side_m,
        if c.noisy_eval { "noisy" } else { "noise-free" },
        c.reference_side_m,
        r.monte_carlo_steps
    );
    let _ = writeln!(
        s,
        "{:>8}  {:>10}  {:>10}  {:>8}  {:>8}  {:>10}  {:>7}  {:>9}",
        "side m", "mean m", "sd m", "t", "df", "p", "row", "Levene p"
    );
    for m in &r.monte_carlo {
        let _ = writeln!(
            s,
            "{:>8.2}  {:>10.4}  {:>10.4}  {:>8}  {:>8}  {:>10}  {:>7}  {:>9}",
            m.side_m,
            m.mean_error_m,
            m.sd_error_m,
            opt(m.t, 3),
            opt(m.df, 2),
            m.p.map_or("—".into(), |p| format!("{p:.3e}")),
            m.reported_row.map_or("ref", |r| match r {
                crate::stats::Row::Student => "student",
                crate::stats::Row::Welch => "welch",
            }),
            opt(m.levene.map(|l| l.p), 3)
        );
    }
}

// ---------------------------------------------------------------------------------------------
// SVG figures

fn write_plots(dir: &Path, r: &Report, mc: Option<&McResult>) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let max_side = r.legs.iter().map(|l| l.side_m).fold(0.0, f64::max).max(0.5);
    let grid: Vec<f64> = (1..=200).map(|i| max_side * i as f64 / 200.0).collect();
    let curve: Vec<LegError> = grid
        .iter()
        .map(|&s| design::leg_error(s, r.leg_factors, r.noise, r.geometry.wheelbase_m))
        .collect();
    plot_fig3(&dir.join("fig3_leg_error.svg"), &curve, max_side)?;
    plot_fig4(&dir.join("fig4_relative_size.svg"), &curve, max_side)?;
    if let Some(mc) = mc {
        plot_fig5(&dir.join("fig5_monte_carlo.svg"), mc)?;
    }
    Ok(())
}

fn plot_fig3(path: &Path, c: &[LegError], max_side: f64) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let ymax = c.iter().map(|l| l.total_deg).fold(0.0, f64::max) * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Orientation error of one straight leg (Fig. 3)",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..max_side, 0.0..ymax)?;
    chart
        .configure_mesh()
        .x_desc("side length L [m]")
        .y_desc("orientation error [deg]")
        .draw()?;
    type Series = (&'static str, RGBColor, fn(&LegError) -> f64);
    let series: [Series; 3] = [
        ("systematic |θ_sys|", BLUE, |l| l.systematic_deg),
        ("non-systematic 1σ", RED, |l| l.nonsystematic_sd_deg),
        ("total", BLACK, |l| l.total_deg),
    ];
    for (name, color, f) in series {
        chart
            .draw_series(LineSeries::new(
                c.iter().map(|l| (l.side_m, f(l))),
                color.stroke_width(2),
            ))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE)
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

fn plot_fig4(path: &Path, c: &[LegError], max_side: f64) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Relative size of the systematic error (Fig. 4)",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..max_side, 0.0..1.0)?;
    chart
        .configure_mesh()
        .x_desc("side length L [m]")
        .y_desc("|θ_sys| / (|θ_sys| + σ_θ)")
        .draw()?;
    chart.draw_series(LineSeries::new(
        c.iter().map(|l| (l.side_m, l.relative_size)),
        BLUE.stroke_width(2),
    ))?;
    root.present()?;
    Ok(())
}

fn plot_fig5(path: &Path, mc: &McResult) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let n = mc.sides.len();
    let ymax = mc
        .sides
        .iter()
        .map(|s| s.mean_error_m + s.sd_error_m)
        .fold(0.0, f64::max)
        * 1.15;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Evaluation error after calibration, mean ± sd (Fig. 5)",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), 0.0..ymax.max(1e-6))?;
    let labels: Vec<String> = mc.sides.iter().map(|s| format!("{} m", s.side_m)).collect();
    chart
        .configure_mesh()
        .x_labels(n)
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < labels.len() {
                labels[i as usize].clone()
            } else {
                String::new()
            }
        })
        .x_desc("calibration square side")
        .y_desc("final position error [m]")
        .draw()?;
    for (i, s) in mc.sides.iter().enumerate() {
        let x = i as f64;
        chart.draw_series(std::iter::once(Rectangle::new(
            [(x - 0.3, 0.0), (x + 0.3, s.mean_error_m)],
            BLUE.mix(0.5).filled(),
        )))?;
        let (lo, hi) = (
            (s.mean_error_m - s.sd_error_m).max(0.0),
            s.mean_error_m + s.sd_error_m,
        );
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(x, lo), (x, hi)],
            BLACK.stroke_width(2),
        )))?;
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(x - 0.1, hi), (x + 0.1, hi)],
            BLACK,
        )))?;
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(x - 0.1, lo), (x + 0.1, lo)],
            BLACK,
        )))?;
    }
    root.present()?;
    Ok(())
}
