//! `odocal segment REC...`: the runs and legs found in a recording.

use super::Outcome;
use crate::calibrate::pipeline::run_label;
use crate::calibrate::session::options;
use crate::segment::segment;
use anyhow::Result;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub input: super::input::InputArgs,
    /// Print JSON: {runs: [{kind, side_m, legs, start_ns, end_ns}], stops}.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub viz: super::viz::VizArgs,
    /// Overwrite existing output files (.rrd, plots).
    #[arg(long)]
    pub force: bool,
}

pub fn run(a: &Args) -> Result<Outcome> {
    let cfg = a.input.config()?;
    let opt = options(&cfg);
    let mut loss = false;
    let mut all = Vec::new();
    for l in a.input.load(&cfg)? {
        loss |= l.data_loss;
        let seg = segment(&l.signals.wheels, &opt.belief, &opt.segment);
        if a.viz.wanted() {
            let mut o = opt.clone();
            o.estimate = false;
            let c = crate::calibrate::pipeline::calibrate(&l.signals, &o);
            let scene =
                crate::calibrate::scene::build(&c, &l.signals, &opt.belief, &l.names.join(", "));
            a.viz.emit(&scene, a.force)?;
        }
        if a.json {
            all.push(serde_json::json!({"recordings": l.names, "runs": seg.runs, "stops": seg.stops, "warnings": l.warnings}));
            continue;
        }
        println!(
            "{}: {} runs, {} stops",
            l.names.join(", "),
            seg.runs.len(),
            seg.stops.len()
        );
        let t0 = l.signals.wheels.t_ns.first().copied().unwrap_or(0);
        let mut n = std::collections::HashMap::new();
        for (i, r) in seg.runs.iter().enumerate() {
            let k = n.entry(r.kind).or_insert(0usize);
            *k += 1;
            println!(
                "  run {i:>3}  {:<28} {:>8.1}–{:>8.1} s  {} legs",
                run_label(r.kind, *k, r.side_m),
                (r.start_ns - t0) as f64 * 1e-9,
                (r.end_ns - t0) as f64 * 1e-9,
                r.legs.len()
            );
            for (j, leg) in r.legs.iter().enumerate() {
                println!(
                    "           leg {j:>2} {:<9} {:>8.3} m {:>8.2}°",
                    format!("{:?}", leg.kind).to_lowercase(),
                    leg.length_m,
                    leg.turn_rad.to_degrees()
                );
            }
        }
        for w in &l.warnings {
            println!("  warning: {w}");
        }
    }
    if a.json {
        let v = if all.len() == 1 {
            all.remove(0)
        } else {
            serde_json::Value::Array(all)
        };
        println!("{}", serde_json::to_string_pretty(&v)?);
    }
    Ok(if loss {
        Outcome::DataLoss
    } else {
        Outcome::Clean
    })
}
