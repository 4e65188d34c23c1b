//! Command-line front end: one module per subcommand, each with its clap `Args` and a `run`.
//! `main.rs` only parses and dispatches; exit codes are defined here.

pub mod calibrate;
pub mod design;
pub mod export;
pub mod free_drive;
pub mod input;
pub mod inspect;
pub mod replay;
pub mod segment;
pub mod simulate;
pub mod viz;

/// How a command finished, mapped to the process exit code (README "Exit codes").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Everything read and computed: exit 0.
    Clean,
    /// Finished, but some input data was lost (truncated or corrupt file): exit 3.
    DataLoss,
}

/// Exit code for errors (bad input, failed analysis).
pub const EXIT_ERROR: i32 = 1;
/// Exit code for command-line usage errors (clap uses 2).
pub const EXIT_USAGE: i32 = 2;
/// Exit code when the command finished with data loss.
pub const EXIT_DATA_LOSS: i32 = 3;

impl Outcome {
    pub fn exit_code(self) -> i32 {
        match self {
            Outcome::Clean => 0,
            Outcome::DataLoss => EXIT_DATA_LOSS,
        }
    }
}
