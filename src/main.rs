//! The `steadyhand` command-line program.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    let verbose = args.verbose;
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            if let Some(detail) = verbose.then(|| cli::verbose_detail(e.as_ref())).flatten() {
                eprintln!("{detail}");
            }
            ExitCode::FAILURE
        }
    }
}
