//! A simulated demonstration written as a demonstration log and read back gives what
//! the rig recorded, to the resolution a recording has (µs board times, f32 wrenches),
//! and the same clock map.
use host::learn::pipeline::process;
use host::record::{Record, raw_demonstration, read_log};
use tools::experiment::demonstrator::{
    Expert, Rig, Variability, demonstrate, processing, write_log,
};

#[test]
fn a_simulated_demonstration_reads_back_from_its_log_at_recording_resolution() {
    let rig = Rig::default();
    let d = demonstrate(
        &Expert::default(),
        &Variability::default(),
        &rig,
        20e-3,
        8.0,
        3,
    )
    .expect("a demonstration");
    let dir = std::env::temp_dir().join(format!("demo-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("demo-3.log");
    let _ = std::fs::remove_file(&path);
    write_log(&d, &rig, 3, &path).expect("writes");
    let log = read_log(&path).expect("reads");
    assert!(log.report.is_clean(), "{}", log.report.summary());
    assert_eq!(log.header.provenance, "simulated: demonstrator seed 3");
    assert_eq!(
        log.header.sensor_to_tip.transform(),
        processing(&rig).sensor_to_tip
    );
    let samples = log
        .records
        .iter()
        .filter(|r| matches!(r, Record::Sample { .. }))
        .count();
    assert_eq!(samples, d.raw.wrenches.len());

    let raw = raw_demonstration(&log).expect("a raw demonstration");
    assert_eq!(raw.clock, d.raw.clock, "the same pairs give the same fit");
    assert_eq!(raw.pose_times, d.raw.pose_times);
    let max = |it: &mut dyn Iterator<Item = f64>| it.fold(0.0f64, f64::max);
    let dt = max(&mut raw
        .wrench_times
        .iter()
        .zip(&d.raw.wrench_times)
        .map(|(a, b)| (a - b).abs()));
    assert!(dt <= 0.5e-6 + 1e-12, "times differ by {dt} s");
    let dw = max(
        &mut raw.wrenches.iter().zip(&d.raw.wrenches).flat_map(|(a, b)| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
        }),
    );
    assert!(dw <= 1e-6, "wrenches differ by {dw} (relative)");
    let dp = max(&mut raw.poses.iter().zip(&d.raw.poses).map(|(a, b)| {
        (a.position - b.position).norm() + (a.rotation.matrix() - b.rotation.matrix()).norm()
    }));
    // A rotation matrix through a unit quaternion and back: rounding of order 1e-12
    // (3.8e-12 measured), far under the marker noise (5 µm).
    assert!(dp <= 1e-10, "poses differ by {dp}");

    println!("log vs memory: times {dt:.1e} s, wrenches {dw:.1e} relative, poses {dp:.1e}");

    // Processed, the two give the same contact phase within the recording's resolution.
    let p = processing(&rig);
    let a = process(&raw, &p).expect("processes from the log");
    let b = process(&d.raw, &p).expect("processes in memory");
    assert_eq!(a.len(), b.len());
    let (mut dw_tip, mut dv_tip) = (0.0f64, 0.0f64);
    for (x, y) in a.iter().zip(&b) {
        for c in 0..10 {
            let e = (x[c] - y[c]).abs();
            if c < 6 {
                dw_tip = dw_tip.max(e)
            } else {
                dv_tip = dv_tip.max(e)
            }
        }
    }
    println!(
        "processed: {} samples, tip wrench within {dw_tip:.1e}, tip velocity within {dv_tip:.1e}",
        a.len()
    );
    // The µs board times move each wrench sample by up to 0.5 µs on the common base,
    // so the interpolated wrench differs by up to that times the wrench's fastest rate
    // (the stiff chain's contact impacts), besides f32's rounding.
    let fastest = b
        .windows(2)
        .flat_map(|w| (0..6).map(move |c| (w[1][c] - w[0][c]).abs() * 1e3))
        .fold(0.0f64, f64::max);
    assert!(
        dw_tip < 1e-4 + 2.0 * 0.5e-6 * fastest && dv_tip < 1e-5,
        "{dw_tip} {dv_tip} (fastest wrench rate {fastest:.0} per s)"
    );
}
