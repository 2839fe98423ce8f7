//! `pegctl identify`: measures the cell's delay and axial stiffness (beyond the paper).

use std::path::Path;
use std::process::ExitCode;

use super::CliResult;

/// `pegctl identify`: the sensor opened as for `pegctl run`, the `[identify]` press and
/// step, the fits printed; with `write`, the cell file's `[delay]` updated. SIGINT or
/// SIGTERM stops the robot; the exit status is then 128 + the signal's number.
pub fn run(path: &Path, write: bool) -> CliResult {
    use host::controller::StopReason;
    use host::identify::IdentifyError;
    host::controller::interrupt::install()
        .map_err(|e| format!("cannot install the SIGINT/SIGTERM handler: {e}"))?;
    let config = host::controller::config::RunConfig::load(path)?;
    if config.identify.is_none() {
        return Err(format!("{}: {}", path.display(), IdentifyError::NoSettings).into());
    }
    let mut out = std::io::stdout();
    let mut sensor = host::controller::run::open_sensor(&config, &mut out)?;
    for line in host::controller::realtime::apply(&config.realtime(), sensor.thread()) {
        println!("{line}");
    }
    let measured = match host::identify::run(&config, &mut sensor) {
        Ok(m) => m,
        Err(IdentifyError::Stopped(StopReason::Interrupted(signal))) => {
            eprintln!("pegctl: stopped by {signal}");
            return Ok(ExitCode::from(signal.exit_status()));
        }
        Err(e) => return Err(e.into()),
    };
    print!("{}", measured.summary());
    if write {
        host::identify::write::write_identified(path, &config, &measured)?;
        println!("wrote them to {}'s [delay] table", path.display());
    } else {
        println!(
            "not written: pass --write to put them in {}'s [delay] table",
            path.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
