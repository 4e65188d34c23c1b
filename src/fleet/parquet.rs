//! Results tables as Parquet files: not in this build (CSV is always available).

use super::results::Row;
use std::path::Path;

/// Whether this build reads and writes Parquet results tables.
pub const SUPPORTED: bool = false;

fn unsupported(path: &Path) -> anyhow::Error {
    anyhow::anyhow!(
        "{}: results tables are CSV files in this version of odocal (Parquet is not supported yet); give a .csv file",
        path.display()
    )
}

pub fn read(path: &Path) -> anyhow::Result<Vec<Row>> {
    Err(unsupported(path))
}

pub fn write(path: &Path, _rows: &[Row]) -> anyhow::Result<()> {
    Err(unsupported(path))
}
