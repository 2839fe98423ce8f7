//! `pegctl run`: insertions on a real cell.

use std::path::Path;
use std::process::ExitCode;

use super::CliResult;

/// `pegctl run`: the checks in order (model, sensor, robot), then the trials. SIGINT
/// or SIGTERM stops the robot and ends the trial (its log says why); the exit status is
/// then 128 + the signal's number.
pub fn run(path: &Path, trials: u32, allow_unstable: bool) -> CliResult {
    use host::controller::run::{self, RunError};
    host::controller::interrupt::install()
        .map_err(|e| format!("cannot install the SIGINT/SIGTERM handler: {e}"))?;
    let config = host::controller::config::RunConfig::load(path)?;
    let mut out = std::io::stdout();
    let model = match run::check_model(&config, allow_unstable, &mut out) {
        Ok(model) => model,
        Err(e @ RunError::Unstable { .. }) => {
            eprintln!("pegctl: {e}");
            return Ok(ExitCode::from(3));
        }
        Err(e) => return Err(e.into()),
    };
    let mut sensor = run::open_sensor(&config, &mut out)?;
    for line in host::controller::realtime::apply(&config.realtime(), sensor.thread()) {
        println!("{line}");
    }
    let summary = run::run_trials(&config, &model, &mut sensor, trials, &mut out)?;
    let stats = sensor.stats();
    println!(
        "sensor: {} polls, {} failed, {} ticks overrun, longest poll {} µs",
        stats.polls, stats.failures, stats.overruns, stats.longest_poll_us
    );
    if let Some(signal) = summary.interrupted() {
        eprintln!("pegctl: stopped by {signal}");
        return Ok(ExitCode::from(signal.exit_status()));
    }
    Ok(if summary.aborted() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
