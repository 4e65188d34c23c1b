//! The `odocal` binary: the command line of [`odocal::run_cli`].

fn main() {
    std::process::exit(odocal::run_cli(std::env::args_os()));
}
