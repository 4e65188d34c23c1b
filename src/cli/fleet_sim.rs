//! `odocal simulate --fleet ROBOTS --days D --out DIR [--change ROBOT:DAY:PARAM:VALUE ...]`:
//! a simulated fleet, `DIR/{robot}/{date}.mcap` and `DIR/fleet_truth.json` (`api::simulate`,
//! sim::fleet).

use super::Outcome;
use anyhow::Result;

pub fn run(args: &super::simulate::Args) -> Result<Outcome> {
    let doc = crate::api::simulate::document(&args.options)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        outln!(
            "wrote {} recordings of {} robot(s) over {} day(s) into {} ({:.1} MB, {:.1} s) and {}",
            doc["recordings"].as_array().map_or(0, |r| r.len()),
            doc["robots"],
            doc["days"],
            args.options.out.display(),
            doc["bytes"].as_f64().unwrap_or(0.0) / 1e6,
            doc["elapsed_s"].as_f64().unwrap_or(0.0),
            args.options.out.join("fleet_truth.json").display()
        );
    }
    Ok(Outcome::Clean)
}
