//! The Mini45 driver and the virtual Mini45 over a real SocketCAN interface, and both
//! against can-utils (`cansend`, `candump`: a CAN client none of us wrote).
//!
//! These need `vcan0` and can-utils, so plain `cargo test` lists them as ignored;
//! `tools/vcan-tests.sh` runs them with `--include-ignored` on a kernel with vcan, or
//! inside a throwaway qemu VM with a Debian kernel where the host kernel has no CAN.
//! Each test uses its own base id, so they can share `vcan0`.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use shared::ati::session::SessionError;
use shared::ati::{Opcode, Status};
use tools::devices::virtual_mini45::{
    FaultPlan, InjectedFault, LoadSource, Mini45Config, VirtualMini45, serve, test_load,
};

use integration::deployment::IFACE;
/// Deadline per answer. Generous: under software emulation, on a host busy with other
/// work, a thread wake-up has taken over 20 ms (one of 10,000 polls timed out at that
/// deadline); a real Mini45 answers in well under one millisecond.
const TIMEOUT_US: u64 = 250_000;

struct RunningSensor {
    faults: Arc<Mutex<FaultPlan>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<std::io::Result<u64>>>,
}

impl Drop for RunningSensor {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn start_sensor(config: Mini45Config, source: impl LoadSource + 'static) -> RunningSensor {
    let sensor = VirtualMini45::new(config, Box::new(source)).expect("invertible calibration");
    let faults = sensor.faults();
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let thread = Some(std::thread::spawn(move || serve(sensor, IFACE, s)));
    std::thread::sleep(Duration::from_millis(50));
    RunningSensor {
        faults,
        stop,
        thread,
    }
}

/// The test load of the n-th loaded answer (one per millisecond at 1 kHz).
fn signal(n: u64) -> [f64; 6] {
    test_load(n as f64 * 1e-3)
}

#[test]
#[ignore = "needs vcan0: run by tools/vcan-tests.sh"]
fn ten_thousand_samples_at_1khz_over_vcan_none_lost() {
    let config = Mini45Config {
        base_id: 0x21,
        ..Mini45Config::default()
    };
    // Unloaded while biasing; then the n-th loaded answer carries signal(n).
    let loaded = Arc::new(AtomicBool::new(false));
    let answered = Arc::new(AtomicU64::new(0));
    let (l, a) = (loaded.clone(), answered.clone());
    let _sensor = start_sensor(config.clone(), move |_t: u64| {
        if l.load(Ordering::SeqCst) {
            signal(a.fetch_add(1, Ordering::SeqCst))
        } else {
            [0.0; 6]
        }
    });
    let mut session = host::sensor::open(IFACE, 0x21, TIMEOUT_US).expect("session over vcan0");
    assert_eq!(session.info().calibration, config.calibration);
    session.take_bias(32).expect("bias");
    loaded.store(true, Ordering::SeqCst);

    let mut bad = Vec::new();
    let mut worst = [0.0f64; 6];
    let start = Instant::now();
    let stats = host::sensor::read_at_rate(&mut session, 1000.0, 10_000, |k, r| match r {
        Ok(w) => {
            let truth = signal(k);
            for (i, x) in w.to_array().iter().enumerate() {
                let e = (f64::from(*x) - truth[i]).abs();
                worst[i] = worst[i].max(e / config.quantisation(i));
                if e > config.quantisation(i) + 1e-6 * truth[i].abs() {
                    bad.push((k, i, *x, truth[i]));
                }
            }
        }
        Err(e) => bad.push((k, 99, f32::NAN, format!("{e:?}").len() as f64)),
    });
    let elapsed = start.elapsed().as_secs_f64();
    eprintln!(
        "vcan: {} samples in {elapsed:.2} s = {:.0} polls/s sustained ({} ticks overrun); worst error / one count: {worst:?}",
        stats.samples,
        stats.polls as f64 / elapsed,
        stats.overruns
    );
    assert_eq!(
        stats.samples,
        10_000,
        "no sample lost: {:?}",
        &bad[..bad.len().min(5)]
    );
    assert!(
        bad.is_empty(),
        "within one count of quantisation: {:?}",
        &bad[..bad.len().min(5)]
    );

    // How fast the driver can poll this bus when not held to a schedule.
    let start = Instant::now();
    let burst = (0..2000).filter(|_| session.poll().is_ok()).count();
    eprintln!(
        "vcan: unthrottled {:.0} polls/s ({burst} of 2000 complete)",
        2000.0 / start.elapsed().as_secs_f64()
    );
    assert_eq!(burst, 2000);
}

#[test]
#[ignore = "needs vcan0: run by tools/vcan-tests.sh"]
fn technician_commands_work_over_vcan() {
    // What `pegctl sensor info | bias | read` do, through the same functions.
    let config = Mini45Config {
        base_id: 0x26,
        ..Mini45Config::default()
    };
    let _sensor = start_sensor(config.clone(), |_t: u64| [0.0; 6]);
    let mut session = host::sensor::open(IFACE, 0x26, TIMEOUT_US).expect("session over vcan0");
    let text = host::sensor::describe(session.info());
    assert!(
        text.contains("serial      FT24601") && text.contains("firmware    4.1 build 7"),
        "{text}"
    );
    assert!(text.contains("1000000 per N"), "{text}");
    let gauges = session.take_bias(20).expect("bias");
    let path = std::env::temp_dir().join("vcan-bias.json");
    host::sensor::BiasFile {
        serial: "FT24601".into(),
        gauges,
        samples: 20,
    }
    .save(&path)
    .expect("saved");
    let loaded =
        host::sensor::BiasFile::load(&path, session.info().serial_str()).expect("same sensor");
    assert_eq!(loaded.gauges, gauges);
    assert!(
        host::sensor::BiasFile::load(&path, "OTHER").is_err(),
        "a bias from another sensor is refused"
    );
    session.set_bias(loaded.gauges);
    let stats = host::sensor::read_at_rate(&mut session, 200.0, 50, |_, r| {
        let w = r.expect("sample").to_array();
        assert!(
            w.iter().all(|x| x.abs() < 0.01),
            "biased at zero load: {w:?}"
        );
    });
    assert_eq!((stats.samples, stats.dropped), (50, 0));
}

#[test]
#[ignore = "needs vcan0: run by tools/vcan-tests.sh"]
fn every_injected_fault_over_vcan_is_its_own_typed_error() {
    let sensor = start_sensor(
        Mini45Config {
            base_id: 0x22,
            ..Mini45Config::default()
        },
        |_t: u64| [1.0, 2.0, 3.0, 0.01, 0.02, 0.03],
    );
    let mut session = host::sensor::open(IFACE, 0x22, TIMEOUT_US).expect("session over vcan0");
    type E = SessionError<socketcan::Error>;
    let cases = [
        (InjectedFault::Silence, "Timeout"),
        (InjectedFault::DropSecondFrame, "MissingSecondFrame"),
        (
            InjectedFault::DelaySecondFrame(3 * TIMEOUT_US),
            "MissingSecondFrame",
        ),
        (InjectedFault::CorruptLength, "WrongLength"),
        (InjectedFault::SwapFrames, "OutOfOrder"),
        (
            InjectedFault::ErrorFlags(Status::TEMPERATURE_HIGH),
            "Status",
        ),
    ];
    for (fault, name) in cases {
        assert!(session.poll().is_ok(), "{fault:?}: clean before");
        *sensor.faults.lock().unwrap() = FaultPlan { fault, every: 1 };
        let r = session.poll();
        let ok = match (&r, fault) {
            (
                Err(E::Timeout {
                    awaiting: Opcode::Gauges,
                }),
                InjectedFault::Silence,
            ) => true,
            (
                Err(E::MissingSecondFrame),
                InjectedFault::DropSecondFrame | InjectedFault::DelaySecondFrame(_),
            ) => true,
            (Err(E::WrongLength { opcode: 0, len: 7 }), InjectedFault::CorruptLength) => true,
            (Err(E::OutOfOrder), InjectedFault::SwapFrames) => true,
            (Err(E::Status(s)), InjectedFault::ErrorFlags(f)) => s.status.contains(f),
            _ => false,
        };
        assert!(ok, "{fault:?} should be {name}, got {r:?}");
        *sensor.faults.lock().unwrap() = FaultPlan::NONE;
        std::thread::sleep(Duration::from_micros(4 * TIMEOUT_US)); // a delayed frame lands, to be drained
        assert!(session.poll().is_ok(), "{fault:?}: recovers");
    }
    assert!(
        session.stats().stale_frames >= 1,
        "the delayed second frame was drained as stale"
    );
}

/// `candump -L` on `vcan0` for one base id; lines come back as `ID#DATA`.
struct Candump(Child);

impl Candump {
    fn start(base_id: u8) -> Self {
        let filter = format!("{IFACE},{:03X}:7F0", u16::from(base_id) << 4);
        let child = Command::new("candump")
            .args(["-L", &filter])
            .stdout(Stdio::piped())
            .spawn()
            .expect("candump (can-utils) must be installed for this test");
        std::thread::sleep(Duration::from_millis(300));
        Candump(child)
    }

    fn stop(mut self) -> Vec<String> {
        std::thread::sleep(Duration::from_millis(300));
        let _ = self.0.kill();
        let out = self.0.stdout.take().expect("piped");
        BufReader::new(out)
            .lines()
            .map_while(Result::ok)
            .filter_map(|l| l.split_whitespace().nth(2).map(str::to_string))
            .collect()
    }
}

fn cansend(frame: &str) {
    let status = Command::new("cansend")
        .args([IFACE, frame])
        .status()
        .expect("cansend (can-utils) must be installed");
    assert!(status.success(), "cansend {frame}");
}

fn hex_f32(x: f32) -> String {
    x.to_bits()
        .to_be_bytes()
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect()
}

#[test]
#[ignore = "needs vcan0 and can-utils: run by tools/vcan-tests.sh"]
fn frames_on_the_wire_are_exactly_the_protocols() {
    let config = Mini45Config {
        base_id: 0x23,
        gauge_offset: [1, 2, 3, 4, 5, 6],
        ..Mini45Config::default()
    };
    let _sensor = start_sensor(config.clone(), |_t: u64| [0.0; 6]);
    let dump = Candump::start(0x23);
    let mut session = host::sensor::open(IFACE, 0x23, TIMEOUT_US).expect("session over vcan0");
    session.poll().expect("one poll");
    let seen = dump.stop();

    // Written out from the protocol layout: the host's requests and the sensor's
    // answers, big-endian fields.
    let mut requests: Vec<String> = ["23F#", "235#", "238#", "237#"].map(String::from).to_vec();
    let mut answers: Vec<String> = [
        "23F#04010007",         // firmware 4.1 build 7
        "235#4654323436303120", // "FT24601 "
        "238#0203",             // N, N·m
        "237#000F4240000F4240", // 1,000,000 counts per N and per N·m
    ]
    .map(String::from)
    .to_vec();
    for (row, r) in config.calibration.iter().enumerate() {
        requests.push(format!("232#{row:02X}"));
        answers.push(format!("232#{}{}", hex_f32(r[0]), hex_f32(r[1])));
        answers.push(format!("233#{}{}", hex_f32(r[2]), hex_f32(r[3])));
        answers.push(format!("234#{}{}", hex_f32(r[4]), hex_f32(r[5])));
    }
    // Zero load: the gauges are the offsets. Status 0, then SG0 SG2 SG4; SG1 SG3 SG5.
    requests.push("230#".into());
    answers.extend(["230#0000000100030005", "231#000200040006"].map(String::from));
    assert_interleaves(&seen, &requests, &answers);
}

/// Asserts that `seen` is `requests` and `answers` merged, each in its own order. Each
/// sender's frames arrive in order, but vcan delivers through per-CPU queues, so a
/// listener may see an answer before the request it answers (it happened in the VM).
/// Where a frame could be either (an echo), which it is taken for changes nothing.
fn assert_interleaves(seen: &[String], requests: &[String], answers: &[String]) {
    let (mut r, mut a) = (requests.iter().peekable(), answers.iter().peekable());
    for frame in seen {
        if r.peek() == Some(&frame) {
            r.next();
        } else if a.peek() == Some(&frame) {
            a.next();
        } else {
            panic!("unexpected {frame}: seen {seen:?}, want {requests:?} and {answers:?}");
        }
    }
    assert!(
        r.peek().is_none() && a.peek().is_none(),
        "missing frames: seen {seen:?}, want {requests:?} and {answers:?}"
    );
}

#[test]
#[ignore = "needs vcan0 and can-utils: run by tools/vcan-tests.sh"]
fn cansend_drives_the_virtual_sensor() {
    let _sensor = start_sensor(
        Mini45Config {
            base_id: 0x25,
            gauge_offset: [1, 2, 3, 4, 5, 6],
            ..Mini45Config::default()
        },
        |_t: u64| [0.0; 6],
    );
    let dump = Candump::start(0x25);
    cansend("25F#");
    cansend("250#00"); // a gauge request with a payload is not a request: ignored
    cansend("250#");
    cansend("256#03"); // select calibration 3: echoed
    let seen = dump.stop();
    let sent = ["25F#", "250#00", "250#", "256#03"].map(String::from);
    let answers = [
        "25F#04010007",
        "250#0000000100030005",
        "251#000200040006",
        "256#03",
    ]
    .map(String::from);
    assert_interleaves(&seen, &sent, &answers);
}

#[test]
#[ignore = "needs vcan0 and can-utils: run by tools/vcan-tests.sh"]
fn the_driver_reads_frames_injected_by_cansend() {
    // A real sensor answers the session's opening questions, then falls silent; a
    // watcher answers the next gauge requests with cansend instead.
    let sensor = start_sensor(
        Mini45Config {
            base_id: 0x24,
            ..Mini45Config::default()
        },
        |_t: u64| [0.0; 6],
    );
    let mut session = host::sensor::open(IFACE, 0x24, 3_000_000).expect("session over vcan0");
    *sensor.faults.lock().unwrap() = FaultPlan {
        fault: InjectedFault::Silence,
        every: 1,
    };

    let replies: Arc<Mutex<Vec<&'static str>>> =
        Arc::new(Mutex::new(vec!["240#8000000100030005", "241#000200040006"]));
    let stop = Arc::new(AtomicBool::new(false));
    let (r, s) = (replies.clone(), stop.clone());
    let (ready_tx, ready) = std::sync::mpsc::channel();
    let watcher = std::thread::spawn(move || {
        use socketcan::{CanSocket, EmbeddedFrame, Socket};
        let socket = CanSocket::open(IFACE).expect("watcher socket");
        socket
            .set_read_timeout(Duration::from_millis(20))
            .expect("timeout");
        let _ = ready_tx.send(());
        while !s.load(Ordering::SeqCst) {
            if let Ok(f) = socket.read_frame() {
                let is_request = matches!(f.id(), socketcan::Id::Standard(id) if id.as_raw() == 0x240)
                    && f.data().is_empty();
                if is_request {
                    for frame in r.lock().unwrap().iter() {
                        cansend(frame);
                    }
                }
            }
        }
    });
    ready.recv().expect("watcher listening");
    // Status 0x8000 (the error summary bit) from a foreign tool is still an error.
    match session.poll() {
        Err(SessionError::Status(sample)) => {
            assert_eq!(sample.gauges, [1, 2, 3, 4, 5, 6]);
            assert!(sample.status.contains(Status::ANY_ERROR));
        }
        other => panic!("{other:?}"),
    }
    *replies.lock().unwrap() = vec!["240#0000000100030005", "241#000200040006"];
    assert_eq!(
        session.poll().expect("clean frames").gauges,
        [1, 2, 3, 4, 5, 6]
    );
    *replies.lock().unwrap() = vec!["240#00000001000300", "241#000200040006"];
    assert!(matches!(
        session.poll(),
        Err(SessionError::WrongLength { opcode: 0, len: 7 })
    ));
    stop.store(true, Ordering::SeqCst);
    let _ = watcher.join();
}

/// What one `pegctl run` printed, and how it exited.
struct RunOutput {
    success: bool,
    stdout: String,
    stderr: String,
}

fn pegctl_run(config: &std::path::Path, trials: u32) -> RunOutput {
    let out = Command::new(integration::deployment::binary("pegctl", "PEGCTL"))
        .args(["run", "--config"])
        .arg(config)
        .args(["--trials", &trials.to_string()])
        .output()
        .expect("pegctl runs");
    RunOutput {
        success: out.status.success(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// The cycle-latency line's figures: p50, p99, max (µs), late cycles, oldest sample (µs).
fn latency_figures(stdout: &str) -> Option<[u64; 5]> {
    let line = stdout.lines().find(|l| l.starts_with("cycle latency"))?;
    let numbers: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter(|s| !s.is_empty())
        .filter_map(|s| s.parse().ok())
        .collect();
    // p50 N µs, p99: "99" then N, max N, over N cycles, N late, one N µs cycle, sample N
    match numbers.as_slice() {
        [_, p50, _, p99, max, _cycles, late, _cycle, oldest] => {
            Some([*p50, *p99, *max, *late, *oldest])
        }
        _ => None,
    }
}

/// The deployment topology (issue 17): `pegctl run` in one process; `cellsim --clock
/// real-time --can vcan0` in another (the virtual FANUC with the physics, the virtual
/// Mini45 loaded by the physics on vcan0); wall-clock time, real UDP, real SocketCAN.
/// Three trials with the retract between them, each starting 0.5 mm off the hole's axis
/// so that the peg meets the chamfer, quiet and then with every CPU kept busy beside it
/// by normal-priority threads; every trial the run names has its log, complete, and in
/// every success the log shows the chamfer's lateral force and the law's lateral
/// command yielding to it. Quiet, every trial must succeed; loaded, the run may instead
/// end at one stop on a late status or a stale sample (said, and counted in the
/// figures); any other stop fails.
/// `cellsim` has CPU 1 to itself, as a separate machine, its receiving and its virtual
/// Mini45 at SCHED_FIFO 70/71 and its physics at normal priority (on an emulated CPU the
/// physics takes most of a cycle: under SCHED_FIFO it starved the kernel's softirq
/// thread, with it the loopback delivery of the statuses; at normal priority beside a
/// normal-priority receiving it delayed the commands into bursts that overflowed the
/// robot's buffer). `pegctl` runs on CPU 0 at its `[realtime]` SCHED_FIFO 80/81 (root
/// in the VM), and the load (two busy threads, normal priority) is on CPU 0 beside it:
/// the cell PC's own CPU, loaded.
#[test]
#[ignore = "needs vcan0: run by tools/vcan-tests.sh"]
fn pegctl_run_against_cellsim_over_vcan_and_udp_in_real_time_quiet_and_loaded() {
    use integration::deployment::{DEPTH, cell_file_text, start_cellsim};
    use integration::run_cell::damper;
    let dir = std::env::temp_dir().join(format!("deployment-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let cell = integration::deployment::cellsim_cell_text();
    let cell_path = dir.join("cellsim.toml");
    std::fs::write(&cell_path, cell).expect("written");
    let address: std::net::SocketAddr = "127.0.0.1:60015".parse().expect("an address");
    let home = tools::devices::virtual_fanuc::VirtualFanuc::new(Default::default()).flange();
    host::model::ModelFile::new("deployment damper", vec![damper(2.0)])
        .save(&dir.join("model.json"))
        .expect("model written");
    let config = |logs: &str| cell_file_text(address, &home, logs, "model.json");
    let mut figures = Vec::new();
    let mut contacts = Vec::new();
    for (name, busy) in [("quiet", 0), ("loaded", 2)] {
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, config(name)).expect("written");
        let _cellsim = start_cellsim(&cell_path, address, DEPTH);
        let stop = Arc::new(AtomicBool::new(false));
        let load: Vec<_> = (0..busy)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let thread = host::controller::realtime::this_thread();
                    host::controller::realtime::pin(thread, 0).expect("CPU 0");
                    let mut x = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        x = std::hint::black_box(
                            x.wrapping_mul(6364136223846793005).wrapping_add(1),
                        );
                    }
                })
            })
            .collect();
        let run = pegctl_run(&path, 3);
        stop.store(true, Ordering::Relaxed);
        load.into_iter().for_each(|t| t.join().expect("joined"));
        println!(
            "--- {name} ({busy} busy threads)\n{}{}",
            run.stdout, run.stderr
        );
        let trials: Vec<&str> = run
            .stdout
            .lines()
            .filter(|l| l.starts_with("trial "))
            .collect();
        let successes = trials
            .iter()
            .filter(|l| l.contains(": success after"))
            .count();
        // The one stop the emulated CPU is allowed under load, counted in the figures:
        // a status or a sensor sample late (its scheduling, not the law's doing).
        let late = |l: &str| {
            l.contains("abort (robot: status late") || l.contains("abort (sensor sample late")
        };
        let late_stops = trials.iter().filter(|l| late(l)).count();
        if name == "quiet" {
            assert!(
                run.success && successes == 3,
                "{name}: every trial must succeed:\n{}{}",
                run.stdout,
                run.stderr
            );
        } else {
            // Under load every trial succeeds, or the run ends at a late stop, said and
            // counted, and nothing ran after it; any other stop fails the test.
            assert!(
                successes + late_stops == trials.len() && late_stops <= 1,
                "{name}: a stop other than a late one:\n{}{}",
                run.stdout,
                run.stderr
            );
            assert!(
                late_stops == 0 || trials.last().is_some_and(|l| late(l)),
                "{}",
                run.stdout
            );
            assert!(
                run.success || late_stops == 1,
                "{}{}",
                run.stdout,
                run.stderr
            );
            assert!(trials.len() == 3 || late_stops == 1, "{}", run.stdout);
        }
        assert_eq!(
            run.stdout
                .matches("retract: back at the start pose")
                .count(),
            trials.len().saturating_sub(1).min(2)
        );
        assert!(
            run.stdout.contains("realtime: control loop SCHED_FIFO 80"),
            "{}",
            run.stdout
        );
        // Every trial the run names has its log, complete; every success met the chamfer
        // and the law yielded to it: read from the log alone (the sensor's wrenches and
        // the commanded tip poses, processed as a demonstration's).
        for (n, line) in (1..).zip(&trials) {
            let log = dir.join(name).join(format!("trial-{n}.log"));
            integration::deployment::complete_log(&log);
            if line.contains(": success after") {
                let law = integration::run_cell::law_in_contact(&log)
                    .unwrap_or_else(|e| panic!("{name} trial {n}: {e}"));
                println!("  {name} trial {n}: {law:?}");
                assert!(
                    !line.contains("no contact")
                        && law.peak_lateral_force > 0.5
                        && law.peak_lateral_speed > 0.2e-3
                        && law.yielding > 0.5,
                    "{name} trial {n}: the law did not act in contact: {law:?}\n{line}"
                );
                contacts.push((name, n, law));
            }
        }
        let f = latency_figures(&run.stdout).expect("the latency line");
        figures.push((name, busy, f, successes, late_stops));
    }
    println!(
        "deployment figures (p50 / p99 / max µs, late cycles, oldest sample µs, successes of 3, late stops):"
    );
    for (name, busy, f, ok, stops) in &figures {
        println!(
            "  {name} ({busy} busy threads): {} / {} / {} µs, {} late, oldest sample {} µs, {ok} of 3, {stops} late stops",
            f[0], f[1], f[2], f[3], f[4]
        );
    }
    println!("contact (peak lateral force N, peak lateral speed mm/s, yielding):");
    for (name, n, law) in &contacts {
        println!(
            "  {name} trial {n}: {:.2} N, {:.2} mm/s, {:.2} over {} samples",
            law.peak_lateral_force,
            law.peak_lateral_speed * 1e3,
            law.yielding,
            law.samples
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
