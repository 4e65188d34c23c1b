//! `calibrate --report FILE.html`: writes each analysis's page (`api::Calibrated::write_reports`)
//! atomically, never over an existing file without `--force`; with several analyses
//! (`--each`) one file per recording, suffixed with its name as `--ros2-control` is.

use anyhow::Result;

pub fn write(a: &super::calibrate::Args, out: &crate::api::Calibrated) -> Result<()> {
    let Some(path) = &a.report else {
        return Ok(());
    };
    let target = crate::api::ReportTarget {
        path: path.clone(),
        force: a.force,
        controller: a.controller.clone(),
        ros1_keys: a.ros1_keys,
    };
    for (path, bytes) in out.write_reports(&target, &[])? {
        eprintln!("wrote {} ({} kB)", path.display(), bytes / 1000);
    }
    Ok(())
}
