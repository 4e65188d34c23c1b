//! `calibrate --report FILE.html`: writes each analysis's page (`api::Calibrated::html_report`)
//! atomically, never over an existing file without `--force`; with several analyses
//! (`--each`) one file per recording, suffixed with its name as `--ros2-control` is.

use anyhow::Result;
use std::io::Write;

pub fn write(a: &super::calibrate::Args, out: &crate::api::Calibrated) -> Result<()> {
    let Some(path) = &a.report else {
        return Ok(());
    };
    let several = out.analyses.len() > 1;
    for (i, an) in out.analyses.iter().enumerate() {
        let page = out.html_report(i, &a.controller, a.ros1_keys)?;
        let path = if several {
            super::calibrate::suffixed(path, &an.names[0])
        } else {
            path.clone()
        };
        crate::output::atomic::write_atomic(&path, a.force, |w| {
            w.write_all(page.as_bytes()).map_err(Into::into)
        })?;
        eprintln!("wrote {} ({} kB)", path.display(), page.len() / 1000);
    }
    Ok(())
}
