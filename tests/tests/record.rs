//! `pegctl record` on a device: the virtual HDD streams through a pty, the recorder
//! opens the pty's slave as the board's serial port, sends bias and start, and logs
//! every slot with a pose file beside it. The virtual board runs on simulated time.
use std::path::PathBuf;
use std::time::Duration;

use host::hdd::HddSource;
use host::learn::kinematics::MarkerBody;
use host::record::{Placement, PoseSource, Record, RecordOptions, read_log, record};
use shared::frames::{Tip, Transform};
use tools::devices::virtual_hdd::{Pty, ServeLimits, VirtualHdd, serve};
use tools::devices::virtual_mini45::{Mini45Config, VirtualMini45};

const SLOTS: u64 = 3_000;

#[test]
fn pegctl_record_logs_every_slot_from_the_virtual_hdd_on_a_pty() {
    let dir = std::env::temp_dir().join(format!("record-pty-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let poses = dir.join("poses.csv");
    let mut text = String::from("t,x,y,z,qw,qx,qy,qz\n");
    for i in 0..2_880 {
        text += &format!("{},0,0,0.1,1,0,0,0\n", f64::from(i) / 960.0);
    }
    std::fs::write(&poses, text).expect("writes");
    // The poses come from a file: the clocks are tied by sync events.
    let sync = dir.join("sync.csv");
    std::fs::write(&sync, "mocap_time,sensor_time\n0.0,1.0\n1.0,2.0\n").expect("writes");

    let pty = Pty::open().expect("openpty");
    let mut master = pty.master.try_clone().expect("dup master");
    let load = |t_us: u64| [1.0, 0.0, 5.0 + (t_us as f64 * 1e-6).sin(), 0.0, 0.0, 0.0];
    let sensor = VirtualMini45::new(Mini45Config::default(), Box::new(load)).expect("sensor");
    let mut hdd = VirtualHdd::new(sensor, 1_000_000).expect("session");
    let board = std::thread::spawn(move || {
        serve(&mut hdd, &mut master, &ServeLimits::simulated(SLOTS)).expect("virtual HDD serves");
    });

    let options = RecordOptions {
        hdd: HddSource::Device {
            path: pty.slave_path.clone(),
            baud: 1_000_000,
            idle_timeout: Duration::from_secs(10),
            commands: HddSource::commands(None, true, true),
            stop_after: true,
        },
        slots: Some(SLOTS),
        poses: PoseSource::Csv(poses),
        sync: Some(sync),
        trial: "pty".into(),
        dir: dir.clone(),
        tip_below_sensor: 0.085,
        marker_to_tip: Placement::from(&Transform::<MarkerBody, Tip>::along_z(-0.15)),
        provenance: "test: virtual HDD on a pty".into(),
    };
    let recorded = record(&options, |_| {}).expect("records");
    board.join().expect("board thread");
    assert!(!recorded.has_faults(), "{recorded:?}");

    let log = read_log(&PathBuf::from(&dir).join("pty.log")).expect("reads");
    assert!(log.report.is_clean(), "{}", log.report.summary());
    let (mut samples, mut gap_slots, mut poses) = (0u64, 0u64, 0u64);
    let mut next_seq = None;
    for r in &log.records {
        match r {
            Record::Sample { host_us, sample } => {
                assert!(host_us.is_some());
                assert!(next_seq.is_none_or(|n| n == sample.seq), "slot order");
                next_seq = Some(sample.seq + 1);
                samples += 1;
            }
            Record::Gap { gap, .. } => {
                next_seq = Some(gap.first_seq + gap.count);
                gap_slots += u64::from(gap.count);
            }
            Record::Pose { .. } => poses += 1,
            _ => {}
        }
    }
    assert_eq!(samples + gap_slots, SLOTS);
    assert_eq!(poses, 2_880);
    assert!(matches!(
        log.records.last(),
        Some(Record::End { summary, .. }) if summary.contains("SlotLimit")
    ));
}
