//! A simulated session written to files: the MCAP recording and, optionally, its ground-truth
//! script as JSON (what `odocal simulate` and [`crate::api::simulate`] do).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;

use super::mcap_out::{write_atomically, write_mcap_file, Counts};
use super::{simulate, Session, SessionSpec};

/// What `simulate` reports (`simulate --json`).
#[derive(Debug, serde::Serialize)]
pub struct Summary {
    pub out: PathBuf,
    pub truth: Option<PathBuf>,
    pub seed: u64,
    pub duration_s: f64,
    pub start_ns: u64,
    pub end_ns: u64,
    pub runs: usize,
    pub messages: Counts,
    pub file_bytes: u64,
    pub elapsed_s: f64,
}

/// Simulates `spec` and writes the recording to `out` (and the script to `truth`); existing
/// files are kept unless `force`. Returns the summary and the session.
pub fn simulate_to_files_with_session(
    spec: &SessionSpec,
    out: &Path,
    truth: Option<&Path>,
    force: bool,
) -> anyhow::Result<(Summary, Session)> {
    let t0 = Instant::now();
    spec.validate()
        .map_err(|e| anyhow::anyhow!("invalid simulation settings: {e}"))?;
    if let Some(t) = truth {
        if t.exists() && !force {
            anyhow::bail!("{} already exists (use --force to overwrite)", t.display());
        }
    }
    let session = simulate(spec);
    let counts = write_mcap_file(&session, out, force)?;
    if let Some(t) = truth {
        write_atomically(t, force, |w| {
            serde_json::to_writer_pretty(&mut *w, &session.script)?;
            use std::io::Write;
            writeln!(w)?;
            Ok(())
        })
        .with_context(|| format!("writing {}", t.display()))?;
    }
    let file_bytes = std::fs::metadata(out)
        .with_context(|| format!("reading the size of {}", out.display()))?
        .len();
    let summary = Summary {
        out: out.to_path_buf(),
        truth: truth.map(Path::to_path_buf),
        seed: spec.seed,
        duration_s: session.duration_s(),
        start_ns: session.script.start_ns,
        end_ns: session.script.end_ns,
        runs: session.script.runs.len(),
        messages: counts,
        file_bytes,
        elapsed_s: t0.elapsed().as_secs_f64(),
    };
    Ok((summary, session))
}

/// [`simulate_to_files_with_session`] without the session.
pub fn simulate_to_files(
    spec: &SessionSpec,
    out: &Path,
    truth: Option<&Path>,
    force: bool,
) -> anyhow::Result<Summary> {
    simulate_to_files_with_session(spec, out, truth, force).map(|(s, _)| s)
}
