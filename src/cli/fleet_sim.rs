//! `odocal simulate --fleet ROBOTS --days D --out DIR [--change ROBOT:DAY:PARAM:VALUE ...]`:
//! a simulated fleet, `DIR/{robot}/{date}.mcap` and `DIR/fleet_truth.json` (sim::fleet).

use super::Outcome;
use crate::sim::fleet::{short_session, Change, FleetSpec};
use anyhow::{Context, Result};
use rayon::prelude::*;

/// The fleet options of `simulate`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct FleetArgs {
    /// Simulate a fleet of this many robots (r0, r1, …): one short session per robot and day
    /// into OUT/{robot}/{date}.mcap, with OUT/fleet_truth.json. The robots' parameters are
    /// drawn around --e-b, --e-d, --e-s and --k-r.
    #[arg(long, value_name = "ROBOTS", value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub fleet: Option<u32>,
    /// Days of the fleet (one session per robot and day).
    #[arg(long, value_name = "D", default_value_t = 7, value_parser = clap::value_parser!(u32).range(1..=3650))]
    pub days: u32,
    /// Date of day 1 (YYYY-MM-DD, UTC); sessions start at 08:00 plus 20 min per robot.
    #[arg(long, value_name = "DATE", default_value = "2026-11-01")]
    pub start_date: String,
    /// A change from a day on: r1:3:E_d:+0.004 steps r1's E_d by +0.004 from day 3 (days
    /// count from 1); an unsigned VALUE sets it; PARAM E_b, E_d, E_s, E_s_per_day (wear:
    /// E_s drifts by VALUE per day) or k. Repeatable, or comma-separated.
    #[arg(
        long,
        value_name = "ROBOT:DAY:PARAM:VALUE",
        allow_hyphen_values = true,
        value_delimiter = ','
    )]
    pub change: Vec<String>,
}

/// The fleet these arguments describe: `robots` robots over `--days` days from
/// `--start-date`, with the `--change`s, each day a short session around the centre's
/// factors, distance scale and noise.
fn fleet_spec(args: &super::simulate::Args, robots: usize) -> Result<FleetSpec> {
    let f = &args.fleet;
    let days = f.days as usize;
    let first_day_ns = crate::fleet::time::parse_date(&f.start_date).ok_or_else(|| {
        anyhow::anyhow!("--start-date '{}' is not a YYYY-MM-DD date", f.start_date)
    })?;
    let changes = f
        .change
        .iter()
        .map(|c| Change::parse(c, robots, days))
        .collect::<Result<Vec<_>, _>>()
        .map_err(anyhow::Error::msg)?;
    let mut session = short_session();
    let centre = args.spec();
    session.factors = centre.factors;
    session.e_s = centre.e_s;
    session.noise = centre.noise;
    if args.noise_free {
        session = session.noise_free();
    }
    Ok(FleetSpec {
        robots,
        days,
        first_day_ns,
        seed: args.seed,
        session,
        changes,
    })
}

/// Simulates the (robot, day) recordings `jobs` into `dir` in parallel: the bytes written.
fn write_recordings(
    spec: &FleetSpec,
    jobs: &[(usize, usize)],
    dir: &std::path::Path,
    force: bool,
) -> Result<u64> {
    Ok(jobs
        .par_iter()
        .map(|&(r, d)| -> Result<u64> {
            let s = spec.session(r, d);
            s.validate().map_err(|e| {
                anyhow::anyhow!("invalid simulation settings for r{r} day {d}: {e}")
            })?;
            let session = crate::sim::simulate(&s);
            let path = dir.join(spec.relative_path(r, d));
            crate::sim::mcap_out::write_mcap_file(&session, &path, force)?;
            Ok(std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0))
        })
        .collect::<Result<Vec<u64>>>()?
        .into_iter()
        .sum())
}

/// Simulates the fleet into `args.out`; returns the summary document (`simulate --fleet
/// --json`): the directory, the recordings written, their bytes and the truth file. Also what
/// the Python binding calls.
pub fn write_fleet(args: &super::simulate::Args, robots: u32) -> Result<serde_json::Value> {
    let (robots, days) = (robots as usize, args.fleet.days as usize);
    let spec = fleet_spec(args, robots)?;
    let dir = &args.out;
    let truth_path = dir.join("fleet_truth.json");
    if truth_path.exists() && !args.force {
        anyhow::bail!(
            "{} already exists (use --force to overwrite the fleet)",
            truth_path.display()
        );
    }
    for r in 0..robots {
        let d = dir.join(format!("r{r}"));
        std::fs::create_dir_all(&d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let jobs: Vec<(usize, usize)> = (0..robots)
        .flat_map(|r| (1..=days).map(move |d| (r, d)))
        .collect();
    let t0 = std::time::Instant::now();
    let bytes = write_recordings(&spec, &jobs, dir, args.force)?;
    crate::sim::mcap_out::write_atomically(&truth_path, args.force, |w| {
        serde_json::to_writer_pretty(&mut *w, &spec.truth_json())?;
        use std::io::Write;
        writeln!(w)?;
        Ok(())
    })
    .with_context(|| format!("writing {}", truth_path.display()))?;
    Ok(serde_json::json!({
        "out": dir,
        "robots": robots,
        "days": days,
        "recordings": jobs.iter().map(|&(r, d)| dir.join(spec.relative_path(r, d))).collect::<Vec<_>>(),
        "bytes": bytes,
        "truth": truth_path,
        "elapsed_s": t0.elapsed().as_secs_f64(),
    }))
}

pub fn run(args: &super::simulate::Args, robots: u32) -> Result<Outcome> {
    let doc = write_fleet(args, robots)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        outln!(
            "wrote {} recordings of {} robot(s) over {} day(s) into {} ({:.1} MB, {:.1} s) and {}",
            doc["recordings"].as_array().map_or(0, |r| r.len()),
            doc["robots"],
            doc["days"],
            args.out.display(),
            doc["bytes"].as_f64().unwrap_or(0.0) / 1e6,
            doc["elapsed_s"].as_f64().unwrap_or(0.0),
            args.out.join("fleet_truth.json").display()
        );
    }
    Ok(Outcome::Clean)
}
