//! `pegctl`: the cell PC's command line (docs/architecture.md).

use std::process::ExitCode;

use clap::Parser;

mod cli;

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    if !cli.moves_robot() {
        // Output into a closed pipe (`pegctl model report m.json | head`) ends the
        // command quietly, as for any Unix tool, where Rust's ignored SIGPIPE made
        // `println!` panic. SAFETY: set once, before any thread starts.
        unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    }
    match cli::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("pegctl: {e}");
            ExitCode::from(2)
        }
    }
}
