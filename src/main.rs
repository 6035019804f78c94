//! The `strapcal` command: see `strapcal --help`.

use std::process::ExitCode;

fn main() -> ExitCode {
    match strapcal::cli::run() {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(1)
        }
    }
}
