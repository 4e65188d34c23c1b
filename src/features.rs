//! What this build of odocal includes, and how to get what it leaves out.
//!
//! The default build is the core (every command; CSV, JSON lines, TUM, JSON and SVG outputs).
//! `--features full` adds Rerun logging (`viz`) and Parquet output (`tables`); the Python
//! wheel is built from the core plus `arrow` (its tables go to pyarrow, which writes Parquet).

/// The cargo command that builds the complete tool.
pub const FULL_BUILD: &str = "cargo build --release --features full";

/// The pip command that builds the Python package with the complete tool (maturin's PEP 517
/// backend reads its build arguments from `MATURIN_PEP517_ARGS`).
pub const FULL_WHEEL: &str = "MATURIN_PEP517_ARGS=\"--features full\" pip install .";

/// `what` (part of cargo feature `feature`) is not in this build: the message says how to
/// get it, for a cargo build and for the Python package.
pub fn missing(what: &str, feature: &str) -> String {
    format!(
        "{what} is not in this build of odocal (cargo feature `{feature}`, part of `full`): \
         rebuild with `{FULL_BUILD}` (or `cargo install --path . --features full`); for the \
         Python package, `{FULL_WHEEL}`"
    )
}

/// The optional parts compiled into this build, by feature name.
pub fn enabled() -> Vec<&'static str> {
    let mut v = Vec::new();
    if cfg!(feature = "viz") {
        v.push("viz");
    }
    if cfg!(feature = "tables") {
        v.push("tables");
    }
    if cfg!(feature = "arrow") {
        v.push("arrow");
    }
    v
}
