use clap::{Parser, Subcommand};
use odocal::cli::{self, EXIT_ERROR};

/// Odometry calibration of two-wheel differential-drive robots from ROS recordings.
#[derive(Parser, Debug)]
#[command(name = "odocal", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Find the runs, estimate k_r/k_l and E_b/E_d with 95 % intervals, verify, write parameters.
    Calibrate(Box<cli::calibrate::Args>),
    /// Replay every run with given parameters (no estimation); stream or save the trajectories.
    Replay(Box<cli::replay::Args>),
    /// Print the runs and legs found in a recording.
    Segment(Box<cli::segment::Args>),
    /// Simulate a full calibration session and write it as a ROS 2 MCAP recording.
    Simulate(Box<cli::simulate::Args>),
    /// Track design (paper §3.4, §4): error budget per side length, Monte Carlo, recommendation.
    Design(Box<cli::design::Args>),
    /// Show what a recording holds: format, duration, topics, types, counts, rates.
    Inspect(Box<cli::inspect::Args>),
    /// Export messages of a topic (or a reconstructed trajectory) to CSV, Parquet, JSON lines or TUM.
    Export(Box<cli::export::Args>),
    /// A fleet over time: per robot, E_b, E_d, E_s, k from results tables, and their changes.
    History(Box<cli::history::Args>),
}

fn main() {
    let cli = Cli::parse();
    cli::install_sigbus_message();
    if let Err(e) = odocal::output::atomic::install_interrupt_cleanup() {
        eprintln!("warning: {e:#}; an interrupted command may leave a temporary file behind");
    }
    let result = match &cli.command {
        Command::Calibrate(a) => cli::calibrate::run(a),
        Command::Replay(a) => cli::replay::run(a),
        Command::Segment(a) => cli::segment::run(a),
        Command::Simulate(a) => cli::simulate::run(a),
        Command::Design(a) => cli::design::run(a),
        Command::Inspect(a) => cli::inspect::run(a),
        Command::Export(a) => cli::export::run(a),
        Command::History(a) => cli::history::run(a),
    };
    match result {
        Ok(outcome) => std::process::exit(outcome.exit_code()),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(EXIT_ERROR);
        }
    }
}
