//! The real cell's path exactly as the README writes it ("On a real cell"), run against
//! the virtual devices as a real cell meets them: the HDD on a pty (`virtual-hdd` in
//! the simulated person's hand, the motion capture's export of each trial beside it),
//! the Mini45 on vcan0 and the FANUC over UDP (`cellsim`, real time). The command lines
//! are read from README.md, so the two cannot drift apart: the only words replaced are
//! the board's device (the pty's path), the trial's name (one per demonstration) and
//! the `demos/*.log` glob (expanded as a shell would).
//!
//! Needs vcan0, so plain `cargo test` lists it as ignored; `tools/vcan-tests.sh` runs
//! it inside its VM.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Instant;

use integration::deployment::{DEPTH, Killed, binary, cell_file_text, start_cellsim};

/// Demonstrations recorded: the person's seeds 1..=DEMONSTRATIONS.
const DEMONSTRATIONS: u64 = 6;

/// The `pegctl` command lines of the README's "On a real cell" block, split into words.
fn readme_commands() -> Vec<Vec<String>> {
    let readme = include_str!("../../README.md");
    let section = readme
        .split("\n## On a real cell")
        .nth(1)
        .expect("README.md has a section \"On a real cell\"");
    let block = section
        .split("```")
        .nth(1)
        .expect("the section opens with a code block");
    block
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(|l| {
            assert!(
                l.starts_with("pegctl ") && !l.contains(['"', '\'', '|', '>', '<', '$', '\\']),
                "README's real-cell block: {l:?} is not a plain pegctl command line"
            );
            l.split_whitespace().map(String::from).collect()
        })
        .collect()
}

/// The value after `flag` in `words`.
fn value<'a>(words: &'a [String], flag: &str) -> &'a str {
    let at = words
        .iter()
        .position(|w| w == flag)
        .unwrap_or_else(|| panic!("{} has no {flag}", words.join(" ")));
    words
        .get(at + 1)
        .unwrap_or_else(|| panic!("{flag} has no value"))
}

/// Runs one README command line (its words after `pegctl`) in `dir`, printing what it
/// said and how long it took.
fn pegctl(dir: &Path, words: &[String]) -> Output {
    let started = Instant::now();
    let out = Command::new(binary("pegctl", "PEGCTL"))
        .args(&words[1..])
        .current_dir(dir)
        .output()
        .expect("pegctl runs");
    println!(
        "$ {} ({:.1} s, {})\n{}{}",
        words.join(" "),
        started.elapsed().as_secs_f64(),
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn said(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// `virtual-hdd` in the person's hand for one demonstration, started ahead of its
/// recording (simulating a demonstration takes an emulated CPU most of a minute).
struct VirtualHdd {
    _process: Killed,
    stderr: std::io::Lines<BufReader<std::process::ChildStderr>>,
}

impl VirtualHdd {
    /// Demonstration `seed`, its markers mounted as `marker_to_tip` says, the motion
    /// capture's export written into `mocap`.
    fn start(seed: u64, mocap: &Path, marker_to_tip: &str) -> Self {
        let mut child = Command::new(binary("virtual-hdd", "VIRTUAL_HDD"))
            .args(["--fast", "--demonstration", &seed.to_string(), "--mocap"])
            .arg(mocap)
            .args(["--marker-to-tip", marker_to_tip])
            .stderr(Stdio::piped())
            .spawn()
            .expect("virtual-hdd starts");
        let stderr = BufReader::new(child.stderr.take().expect("piped")).lines();
        Self {
            _process: Killed(child),
            stderr,
        }
    }

    /// The pty, once the demonstration is simulated and its export written.
    fn pty(&mut self) -> PathBuf {
        self.stderr
            .by_ref()
            .map_while(Result::ok)
            .inspect(|l| println!("  virtual-hdd: {l}"))
            .find_map(|l| {
                l.strip_prefix("virtual HDD on ")
                    .and_then(|rest| rest.split(':').next())
                    .map(PathBuf::from)
            })
            .expect("virtual-hdd names its pty")
    }
}

/// The real-cell path, end to end: record → learn fit → identify → model report →
/// model cap → run, each as the README writes it.
#[test]
#[ignore = "needs vcan0: run by tools/vcan-tests.sh"]
fn the_readmes_real_cell_path_runs_as_written() {
    let commands = readme_commands();
    let steps: Vec<String> = commands
        .iter()
        .map(|w| match w.get(1).map(String::as_str) {
            Some(group @ ("learn" | "model")) => format!("{group} {}", w.get(2).map_or("", |s| s)),
            Some(other) => other.to_string(),
            None => String::new(),
        })
        .collect();
    assert_eq!(
        steps,
        [
            "record",
            "learn fit",
            "identify",
            "model report",
            "model cap",
            "run"
        ],
        "the README's real-cell path, in order"
    );
    let [record, fit, identify, report, cap, run] = &commands[..] else {
        unreachable!("six steps, checked above")
    };

    let dir = std::env::temp_dir().join(format!("real-cell-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");

    // The cell file the engineer wrote (here for the virtual cell under emulation), its
    // model the one `model cap` writes, and the virtual FANUC's cell beside it.
    let config = value(identify, "--config");
    assert_eq!(
        config,
        value(cap, "--config"),
        "identify and cap read one cell file"
    );
    assert_eq!(
        config,
        value(run, "--config"),
        "cap and run read one cell file"
    );
    let learned = value(fit, "--out");
    for (step, words) in [("model report", report), ("model cap", cap)] {
        assert_eq!(
            words.get(3).map(String::as_str),
            Some(learned),
            "{step} reads the model learn fit wrote"
        );
    }
    let address: std::net::SocketAddr = "127.0.0.1:60015".parse().expect("an address");
    let home = tools::devices::virtual_fanuc::VirtualFanuc::new(Default::default()).flange();
    let capped = value(cap, "--out");
    let cell_file = dir.join(config);
    std::fs::write(
        &cell_file,
        cell_file_text(address, &home, "trials", capped) + integration::run_cell::IDENTIFY,
    )
    .expect("written");
    let cellsim_cell = dir.join("cellsim.toml");
    std::fs::write(&cellsim_cell, integration::deployment::cellsim_cell_text()).expect("written");

    // 1. Record each demonstration: the HDD's stream from the pty, the motion capture's
    // export of the same trial beside it.
    let peg = tools::cell::physics::geometry::Geometry::default().peg_length;
    let tip_below_sensor: f64 = value(record, "--tip-below-sensor")
        .parse()
        .expect("a number");
    assert!(
        (tip_below_sensor - peg).abs() < 1e-6,
        "the README's --tip-below-sensor {tip_below_sensor} m is not the HDD's peg ({peg} m)"
    );
    // Where the logs go: the fit's glob, `<dir>/*.log`, `record`'s --dir (or its default).
    let glob = fit
        .iter()
        .find(|w| w.contains('*'))
        .expect("learn fit reads the logs by a glob");
    let logs = glob
        .strip_suffix("/*.log")
        .unwrap_or_else(|| panic!("{glob}: expected <dir>/*.log"));
    if record.iter().any(|w| w == "--dir") {
        assert_eq!(
            value(record, "--dir"),
            logs,
            "record writes where learn fit reads"
        );
    }
    let device = value(record, "--device").to_string();
    let trial = value(record, "--trial").to_string();
    let hdds: Vec<(u64, VirtualHdd)> = (1..=DEMONSTRATIONS)
        .map(|seed| {
            let mocap = dir.join(format!("mocap-{seed:02}"));
            (
                seed,
                VirtualHdd::start(seed, &mocap, value(record, "--marker-to-tip")),
            )
        })
        .collect();
    for (seed, mut hdd) in hdds {
        let pty = hdd.pty();
        // The motion capture's export of this trial, where the command reads it.
        for (flag, file) in [("--poses", "poses.csv"), ("--sync", "sync.csv")] {
            let from = dir.join(format!("mocap-{seed:02}")).join(file);
            std::fs::copy(&from, dir.join(value(record, flag))).expect("the export copied");
        }
        let words: Vec<String> = record
            .iter()
            .map(|w| {
                if *w == device {
                    pty.display().to_string()
                } else if *w == trial {
                    format!("demo-{seed:02}")
                } else {
                    w.clone()
                }
            })
            .collect();
        let out = pegctl(&dir, &words);
        assert!(
            out.status.success(),
            "record, demonstration {seed}:\n{}",
            said(&out)
        );
        let log = dir.join(logs).join(format!("demo-{seed:02}.log"));
        let read =
            host::record::read_log(&log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
        assert!(read.report.is_clean(), "{}", read.report.summary());
        let syncs = read
            .records
            .iter()
            .filter(|r| matches!(r, host::record::Record::Sync { .. }))
            .count();
        assert!(syncs >= 2, "{}: {syncs} sync pairs", log.display());
    }

    // 2. Learn from every log the glob names, as a shell expands it.
    let mut logs_found: Vec<String> = std::fs::read_dir(dir.join(logs))
        .expect("the logs' folder")
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|name| name.ends_with(".log"))
        .map(|name| format!("{logs}/{name}"))
        .collect();
    logs_found.sort();
    assert_eq!(logs_found.len(), DEMONSTRATIONS as usize);
    let words: Vec<String> = fit
        .iter()
        .flat_map(|w| {
            if w == glob {
                logs_found.clone()
            } else {
                vec![w.clone()]
            }
        })
        .collect();
    let out = pegctl(&dir, &words);
    assert!(out.status.success(), "learn fit:\n{}", said(&out));
    let model = dir.join(learned);
    host::model::ModelFile::load(&model).unwrap_or_else(|e| panic!("{}: {e}", model.display()));

    // 3. Identify the cell's delay and axial stiffness, written into the cell file.
    let before = std::fs::read_to_string(&cell_file).expect("the cell file");
    {
        let _cellsim = start_cellsim(&cellsim_cell, address, DEPTH);
        let out = pegctl(&dir, identify);
        assert!(out.status.success(), "identify:\n{}", said(&out));
    }
    let after = std::fs::read_to_string(&cell_file).expect("the cell file");
    assert_ne!(before, after, "identify --write changed nothing");
    let config = host::controller::config::RunConfig::load(&cell_file)
        .unwrap_or_else(|e| panic!("the identified cell file: {e}"));
    assert!(config.delay.is_some(), "identify wrote a [delay] table");

    // 4. The report: both checks' verdicts, whichever they are (a model as learned
    // usually fails the delay check: exit status 3).
    let out = pegctl(&dir, report);
    assert!(
        matches!(out.status.code(), Some(0 | 3)),
        "model report:\n{}",
        said(&out)
    );
    let text = said(&out);
    assert!(
        text.contains("Theorem 1") && text.contains("delay"),
        "{text}"
    );

    // 5. Cap the model to the identified loop.
    let out = pegctl(&dir, cap);
    assert!(out.status.success(), "model cap:\n{}", said(&out));
    let capped_path = dir.join(capped);
    host::model::ModelFile::load(&capped_path)
        .unwrap_or_else(|e| panic!("{}: {e}", capped_path.display()));

    // 6. Run the insertions: the capped model passes both checks, every trial runs and
    // is logged in full.
    let trials: usize = value(run, "--trials").parse().expect("a count");
    let out = {
        let _cellsim = start_cellsim(&cellsim_cell, address, DEPTH);
        pegctl(&dir, run)
    };
    let text = said(&out);
    let lines: Vec<&str> = text.lines().filter(|l| l.starts_with("trial ")).collect();
    let successes = lines
        .iter()
        .filter(|l| l.contains(": success after"))
        .count();
    // The one stop the emulated CPU may cause (its physics takes 40–100 ms of an 8 ms
    // cycle at times): the robot's buffer running dry, a status or a sensor sample
    // late; the run ends there. Any other way for a trial to end but a success, a jam
    // or a timeout (the model's own results) fails the test.
    let emulation = |l: &str| {
        l.contains("abort (robot: robot stopped taking commands")
            || l.contains("abort (robot: status late")
            || l.contains("abort (sensor sample late")
    };
    let jams = lines
        .iter()
        .filter(|l| l.contains(": jam after") || l.contains(": timeout after"))
        .count();
    let stops = lines.iter().filter(|l| emulation(l)).count();
    println!(
        "real-cell path: {successes} of {} insertions succeeded, {jams} jammed or timed out, {stops} stopped by the emulated CPU's timing",
        lines.len()
    );
    assert_eq!(
        successes + jams + stops,
        lines.len(),
        "a trial ended otherwise:\n{text}"
    );
    assert!(
        lines.len() == trials || (stops == 1 && lines.last().is_some_and(|l| emulation(l))),
        "every trial ran, or the run ended at one emulation stop:\n{text}"
    );
    assert!(stops <= 1, "{text}");
    let trials = lines.len();
    for n in 1..=trials {
        let log = dir.join("trials").join(format!("trial-{n}.log"));
        integration::deployment::complete_log(&log);
    }
    assert!(successes > 0, "no insertion succeeded:\n{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
