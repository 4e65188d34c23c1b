//! The `odocal` binary: the command line of [`odocal::cli::main`].

fn main() {
    std::process::exit(odocal::cli::main(std::env::args_os()));
}
