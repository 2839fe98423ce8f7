//! The deployment topology the tests run in `tools/vcan-tests.sh`'s VM: `pegctl` in
//! one process; `cellsim --clock real-time --can vcan0` in another (the virtual FANUC
//! with the physics, the virtual Mini45 loaded by the physics on vcan0); wall-clock
//! time, real UDP, real SocketCAN, on an emulated CPU (qemu TCG).

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use nalgebra::Isometry3;

use crate::run_cell::{APPROACH_MM, config_text_for};

/// The CAN interface the VM sets up.
pub const IFACE: &str = "vcan0";

/// Commands both ends buffer under software emulation (see [`cell_file_text`]).
pub const DEPTH: usize = 6;

/// A binary the deployment tests run: `$var` (the VM runner copies them in and says
/// where), else beside the test's own binary's folder (`target/debug`).
pub fn binary(name: &str, var: &str) -> PathBuf {
    if let Some(path) = std::env::var_os(var) {
        return path.into();
    }
    let exe = std::env::current_exe().expect("the test binary's path");
    let debug = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("target/debug");
    debug.join(name)
}

/// The cell `cellsim` serves in these tests: the shipped j519 cell on a compliant
/// wrist (the in-process run tests' soft mount, 2 kN/m lateral, 20 kN/m axial,
/// 300 N·m/rad) and no arm structure in series (its `[structure]` rigid), the cell the
/// deployment test was measured on, with the longest physics substep the cell file
/// accepts (the physics must keep up with wall time on an emulated CPU).
pub fn cellsim_cell_text() -> String {
    let mut cell = String::new();
    let mut table = "";
    for line in include_str!("../../tools/cells/j519.toml").lines() {
        if line.starts_with('[') {
            table = if line.starts_with("[mount]") {
                "mount"
            } else if line.starts_with("[structure]") {
                "structure"
            } else {
                ""
            };
        }
        let key = line.split('=').next().unwrap_or("").trim();
        cell += &match (table, key) {
            ("mount", "lateral_n_m") => "lateral_n_m = 2000.0".to_string(),
            ("mount", "axial_n_m") => "axial_n_m = 20000.0".to_string(),
            ("mount", "tilt_nm_rad" | "twist_nm_rad") => format!("{key} = 300.0"),
            ("structure", "lateral_n_m" | "axial_n_m" | "tilt_nm_rad" | "twist_nm_rad") => {
                format!("{key} = inf")
            }
            ("structure", "link_mass_kg") => "link_mass_kg = 0.0".to_string(),
            // The physics must keep up with wall time on an emulated CPU: the longest
            // substep the cell file accepts.
            (_, "substep_us") => "substep_us = 100.0".to_string(),
            _ => line.to_string(),
        };
        cell.push('\n');
    }
    cell
}

/// A cell file for `pegctl` against [`start_cellsim`]'s cell at `address`, its trial
/// logs in `logs`, its model `model`.
///
/// Under software emulation (qemu TCG, a CPU 10–50× slower than the cell PC's) the
/// status-to-command latency reaches tens of ms a few times a minute: both ends
/// buffer [`DEPTH`] = 6 commands (48 ms) instead of 3, and the file's `[delay]` says so
/// (6 × 8 ms + the servo's 16 ms), with the feed slowed to 5 mm/s to stay inside it.
/// (At 8, two catching-up commands beyond the robot's 10 overflowed its buffer.) The
/// status deadline (500 ms), the sensor's (100 ms, and samples up to 100 ms old) are
/// widened and the Mini45 polled every 4 ms: at 1 kHz its CAN round trips alone take
/// an emulated CPU. A cell PC keeps the defaults.
pub fn cell_file_text(
    address: SocketAddr,
    home: &Isometry3<f64>,
    logs: &str,
    model: &str,
) -> String {
    let text = config_text_for(address, home, 60.0)
        .replace("start_depth = 3", &format!("start_depth = {DEPTH}"))
        .replace(
            "transport_delay_ms = 40.0",
            &format!("transport_delay_ms = {}", DEPTH * 8 + 16),
        )
        .replace("speed_mm_s = 8.0", "speed_mm_s = 5.0")
        .replace(
            "status_timeout_ms = 2000.0   # lock-step: a status comes once the physics has run",
            "status_timeout_ms = 500.0   # qemu TCG",
        )
        .replace(
            "interface = \"vcan-unused\"",
            &format!("interface = \"{IFACE}\""),
        )
        .replace(
            "timeout_us = 2000",
            "timeout_us = 100000\npoll_period_us = 4000",
        )
        .replace("max_sample_age_ms = 5.0", "max_sample_age_ms = 100.0")
        .replace("dir = \"trials\"", &format!("dir = \"{logs}\""))
        .replace("path = \"model.json\"", &format!("path = \"{model}\""));
    text + "\n[realtime]\npriority = 80\nlock_memory = true\ncontrol_cpu = 0\npoller_cpu = 0\n"
}

/// `cellsim` serving `cell` in real time on `address` with its Mini45 on vcan0, buffering
/// `depth` commands, on CPU 1: started afresh (the robot at home, the peg at rest), killed
/// when dropped however the test ends (its virtual Mini45 must not answer the next test).
pub fn start_cellsim(cell: &Path, address: SocketAddr, depth: usize) -> Killed {
    let mut cellsim = Command::new(binary("cellsim", "CELLSIM"))
        .args(["--start-depth", &depth.to_string(), "--cpu", "1"])
        // Off the axis: the peg meets the hole's chamfer and the law must centre it.
        .args(["--hole-offset-mm", "0.5", "0"])
        .args(["--realtime-priority", "70"])
        .args(["--clock", "real-time", "--can", IFACE])
        .args([
            "--approach-mm",
            &APPROACH_MM.to_string(),
            "--addr",
            &address.to_string(),
        ])
        .arg("--cell")
        .arg(cell)
        .stderr(Stdio::piped())
        .spawn()
        .expect("cellsim starts");
    let mut lines = BufReader::new(cellsim.stderr.take().expect("piped")).lines();
    let ready = lines
        .by_ref()
        .map_while(Result::ok)
        .inspect(|l| eprintln!("{l}"))
        .any(|l| l.contains("virtual FANUC"));
    assert!(ready, "cellsim did not start");
    std::thread::spawn(move || lines.map_while(Result::ok).for_each(|l| eprintln!("{l}")));
    Killed(cellsim)
}

/// A child process killed when dropped.
pub struct Killed(pub Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A trial's log read back: clean, and ending with its `End` record (else the test
/// fails, naming the log).
pub fn complete_log(path: &Path) -> host::record::Log {
    let read = host::record::read_log(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        read.report.is_clean(),
        "{}: {}",
        path.display(),
        read.report.summary()
    );
    assert!(
        matches!(read.records.last(), Some(host::record::Record::End { .. })),
        "{} ends with its End record",
        path.display()
    );
    read
}
