//! `teach` as a user runs it: simulated demonstrations to a stable model file.
use std::process::Command;

use host::learn::joint::JointSample;
use host::learn::pipeline::process;
use tools::experiment::demonstrator::{
    Expert, Rig, RigRecording, Truth, Variability, demonstrate_with_truth,
};

#[test]
fn teach_writes_a_stable_model_and_reports_the_held_out_error() {
    let dir = std::env::temp_dir().join(format!("teach-test-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_teach"))
        .args([
            "--demos",
            "8",
            "--held-out",
            "2",
            "--components",
            "3",
            "--k-curve",
            "1,3",
            "--out",
        ])
        .arg(&dir)
        .output()
        .expect("teach runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("verdict: STABLE"), "{text}");
    assert!(text.contains("held-out prediction error"), "{text}");
    // The model it wrote loads, verifies and compiles.
    let model = host::model::ModelFile::load(&dir.join("model.json")).expect("a valid model file");
    assert_eq!(
        model
            .compile(&dir.join("model.json"))
            .expect("compiles")
            .len(),
        3
    );
    // Every demonstration it learned from is a demonstration log that reads back clean.
    let logs: Vec<_> = std::fs::read_dir(dir.join("demos"))
        .expect("a demos folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    assert_eq!(logs.len(), 10, "{logs:?}");
    for path in &logs {
        let log = host::record::read_log(path).expect("a demonstration log");
        assert!(log.report.is_clean(), "{}", log.report.summary());
        assert!(
            log.header
                .provenance
                .starts_with("simulated: demonstrator seed")
        );
    }

    // `pegctl learn eval`'s path (each log processed with the geometry its own header
    // records) gives exactly the held-out figure teach printed from its rig's settings:
    // the logs carry the geometry.
    let gmr = model.compile(&dir.join("model.json")).expect("compiles");
    let mut errors = host::learn::eval::Errors::default();
    for seed in [9u64, 10] {
        let path = dir.join("demos").join(format!("demo-{seed}.log"));
        let log = host::record::read_log(&path).expect("reads");
        if !went_in(&log) {
            continue; // the person redid it; teach leaves it out
        }
        if let Ok(samples) = host::chain::contact_samples(&log) {
            errors.add(&gmr, &samples);
        }
    }
    assert!(!errors.values.is_empty());
    assert!(
        text.contains(&errors.summary()),
        "{}\nnot in\n{text}",
        errors.summary()
    );

    // `pegctl learn fit`'s chain on the same logs: a model the cell runs.
    let taught: Vec<std::path::PathBuf> = (1..=8u64)
        .map(|seed| dir.join("demos").join(format!("demo-{seed}.log")))
        .collect();
    let demos = host::chain::read_demonstrations(&taught);
    // A demonstration that slid in under 0.5 N has no contact phase and is set aside
    // with that reason; nothing else may be.
    assert!(
        demos.skipped.iter().all(|(_, e)| matches!(
            e,
            host::chain::TeachError::Process(host::learn::pipeline::ProcessError::Trim(
                host::learn::trim::TrimError::NoContact { .. }
            ))
        )),
        "{:?}",
        demos.skipped
    );
    assert!(
        demos.samples.len() >= 5,
        "{} processed",
        demos.samples.len()
    );
    let prepared =
        host::chain::prepare(&demos.samples, host::chain::TimeBase::Resampled).expect("pools");
    let mut options = host::chain::LearnOptions::default();
    options.fit.components = 3;
    options.fit.em_starts = 2;
    options.fit.em.reg_covar = 1e-3;
    options.fit.em.threads = 1;
    let learned = host::chain::learn(&prepared.samples, &options, &mut |_| {}).expect("fits");
    let refit = dir.join("refit.json");
    learned
        .save("learned: 8 demonstration logs", &refit)
        .expect("fits from logs");
    let refit = host::model::ModelFile::load(&refit).expect("a valid model file");
    assert_eq!(refit.mixture.len(), 3);
    assert!(
        refit.provenance.contains("8 demonstration logs"),
        "{}",
        refit.provenance
    );
}

/// Whether the demonstration in `log` went in, as its closing summary records (what
/// the operator knows of a demonstration besides the log's streams).
fn went_in(log: &host::record::Log) -> bool {
    log.records.iter().any(|r| {
        matches!(r, host::record::Record::End { summary, .. } if summary.contains("reached true"))
    })
}

#[test]
fn the_model_is_fitted_to_what_the_logs_hold_and_nothing_else() {
    // The learner is never handed the person's hidden skill or hand: the samples the
    // mixture was fitted to are exactly the ones made from the log files' bytes, read
    // by a reader written here from docs/recording.md (not `host::record`), and those
    // bytes hold what the rig's devices measured, noise included, not the truth.
    let dir = std::env::temp_dir().join(format!("teach-logs-only-{}", std::process::id()));
    let options = tools::experiment::teach::TeachOptions {
        demos: 6,
        held_out: 1,
        components: Some(2),
        seed: 11,
        out: dir.clone(),
        k_curve: vec![],
        ..Default::default()
    };
    let taught = tools::experiment::teach::teach(&options).expect("teaches");
    let rig = Rig::default();
    let mut from_bytes = Vec::new();
    for seed in 11..17u64 {
        let path = dir.join("demos").join(format!("demo-{seed}.log"));
        let log = bytes::parse(&std::fs::read(&path).expect("reads")).expect("a log");
        // The host's reader finds the same header and records in the same bytes.
        let host_log = host::record::read_log(&path).expect("reads");
        assert_eq!(
            log.header,
            bytes::Header::of(&host_log.header),
            "seed {seed}"
        );
        let host_records: Vec<_> = host_log.records.iter().map(bytes::Rec::of).collect();
        assert_eq!(log.records, host_records, "seed {seed}");
        // They are what the devices measured, and not the truth.
        let (d, truth) = demonstrate_with_truth(
            &Expert::default(),
            &Variability::default(),
            &rig,
            tools::experiment::teach::DEMONSTRATION_DEPTH,
            tools::experiment::teach::LONGEST_DEMONSTRATION,
            seed,
        )
        .expect("runs");
        measured_not_truth(seed, &log, &d.recording, &truth, &rig);
        if log.went_in() {
            from_bytes.push(
                process(&log.raw().expect("clocks fit"), &log.header.processing())
                    .expect("processes"),
            );
        }
    }
    let prepared =
        host::chain::prepare(&from_bytes, host::chain::TimeBase::Resampled).expect("pools");
    assert!(!prepared.samples.is_empty());
    same(&prepared.samples, &taught.recorded.samples, "recorded");
    // The intended velocity too: the hand it removes is estimated from the same bytes.
    use host::learn::intent;
    let hand = intent::estimate(&from_bytes, 1000.0, intent::TOUCH_WINDOW_S).expect("a hand");
    assert_eq!(hand, taught.hand);
    let intended: Vec<_> = from_bytes
        .iter()
        .map(|d| hand.intended(d, 1000.0))
        .collect();
    let prepared =
        host::chain::prepare(&intended, host::chain::TimeBase::Resampled).expect("pools");
    same(&prepared.samples, &taught.intended.samples, "intended");
}

/// The samples the fit used (`fitted`) are exactly those from the log bytes.
fn same(from_bytes: &[JointSample], fitted: &[JointSample], what: &str) {
    assert_eq!(from_bytes.len(), fitted.len(), "{what}: sample counts");
    if let Some(k) = (0..fitted.len()).find(|&k| from_bytes[k] != fitted[k]) {
        panic!(
            "{what}: fitted sample {k} is not the log bytes': {:?} against {:?}",
            fitted[k], from_bytes[k]
        );
    }
}

/// The log of `seed` holds `recording` to the log's resolution (µs, f32), and the
/// recording is measured: off the noise-free truth by the rig's noise, no less, no more.
fn measured_not_truth(
    seed: u64,
    log: &bytes::Log,
    recording: &RigRecording,
    truth: &Truth,
    rig: &Rig,
) {
    let (samples, poses, sync) = (log.samples(), log.poses(), log.sync());
    assert_eq!(samples.len(), recording.wrenches().len(), "seed {seed}");
    assert_eq!(poses.len(), recording.poses().len(), "seed {seed}");
    assert_eq!(sync, recording.sync(), "seed {seed}");
    for (k, s) in samples.iter().enumerate() {
        assert_eq!(
            (s.seq, s.host_us, s.status),
            (k as u32, None, 0),
            "seed {seed}"
        );
        let t = recording.wrench_times()[k];
        assert!(
            (s.time_us as f64 * 1e-6 - t).abs() <= 0.5e-6 + 1e-12,
            "seed {seed}"
        );
        assert_eq!(
            s.wrench,
            recording.wrenches()[k].map(|x| x as f32),
            "seed {seed}"
        );
    }
    for (k, p) in poses.iter().enumerate() {
        let r = &recording.poses()[k];
        assert_eq!(p.mocap_time, recording.pose_times()[k], "seed {seed}");
        assert_eq!(
            p.position,
            [r.position.x, r.position.y, r.position.z],
            "seed {seed}"
        );
        // Through a unit quaternion and back: rounding of order 1e-12.
        let dr = (p.rotation().matrix() - r.rotation.matrix()).norm();
        assert!(dr < 1e-10, "seed {seed}: rotation {k} off by {dr:e}");
    }
    // The sensor's noise is in the logged wrenches: per channel, what is left after the
    // noise-free load has the rig's standard deviation (within 10 %: over ≥ 2,000
    // samples the estimate's own spread is under 2 %) and no bias. A noise-free value
    // leaves only f32 rounding; another signal leaves far more.
    assert_eq!(truth.load.len(), samples.len());
    for c in 0..6 {
        let residual: Vec<f64> = samples
            .iter()
            .zip(&truth.load)
            .map(|(s, l)| f64::from(s.wrench[c]) - l[c])
            .collect();
        noise_like(seed, &format!("wrench {c}"), &residual, rig.wrench_noise[c]);
    }
    // The logged poses are the motion capture's: the marker's true pose plus its noise,
    // not the intended twist integrated nor the noise-free pose. The log holds no
    // velocity (its reader takes no record but samples, poses, sync pairs and the end).
    assert_eq!(truth.marker.len(), poses.len());
    for c in 0..3 {
        let residual: Vec<f64> = poses
            .iter()
            .zip(&truth.marker)
            .map(|(p, m)| p.position[c] - m.position[c])
            .collect();
        noise_like(seed, &format!("position {c}"), &residual, rig.marker_noise);
    }
}

/// `residual` is zero-mean noise of standard deviation `sigma`.
fn noise_like(seed: u64, what: &str, residual: &[f64], sigma: f64) {
    let n = residual.len() as f64;
    let mean = residual.iter().sum::<f64>() / n;
    let sd = (residual.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!(
        n >= 2000.0 && (sd / sigma - 1.0).abs() < 0.1 && mean.abs() < 5.0 * sigma / n.sqrt(),
        "seed {seed}, {what}: logged − truth has sd {sd:.3e} (the rig's {sigma:.3e}), mean {mean:.2e} over {n}"
    );
}

/// A reader of demonstration logs written from docs/recording.md, independent of
/// `host::record`: frames `COBS(postcard(body) ‖ CRC-32C LE) ‖ 0x00`, the header, then
/// entries. It takes only the records a simulated log may hold.
mod bytes {
    use host::learn::align::{AlignError, ClockMap};
    use host::learn::kinematics::Pose;
    use host::learn::pipeline::{Processing, RawDemonstration};
    use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};
    use shared::frames::Transform;

    /// The header's fields, in order.
    #[derive(Debug, PartialEq)]
    pub struct Header {
        pub format: String,
        pub version: u64,
        pub trial: String,
        /// Rotation rows then origin, f32.
        pub sensor_to_tip: ([[f32; 3]; 3], [f32; 3]),
        pub marker_to_tip: ([[f32; 3]; 3], [f32; 3]),
        pub units: String,
        pub provenance: String,
    }

    #[derive(Debug, PartialEq)]
    pub struct Sample {
        pub host_us: Option<u64>,
        pub seq: u32,
        pub time_us: u64,
        pub wrench: [f32; 6],
        pub status: u16,
    }

    #[derive(Debug, PartialEq)]
    pub struct LoggedPose {
        pub host_us: Option<u64>,
        pub mocap_time: f64,
        pub position: [f64; 3],
        /// `[w, x, y, z]`.
        pub orientation: [f64; 4],
    }

    #[derive(Debug, PartialEq)]
    pub enum Rec {
        Sample(Sample),
        Pose(LoggedPose),
        Sync(f64, f64),
        End(u64, String),
        /// A record a simulated log must not hold (the host's, for the comparison).
        Other,
    }

    pub struct Log {
        pub header: Header,
        pub records: Vec<Rec>,
    }

    fn crc32c(data: &[u8]) -> u32 {
        let mut crc = !0u32;
        for &b in data {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 == 1 {
                    (crc >> 1) ^ 0x82F6_3B78
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }

    fn cobs_decode(frame: &[u8]) -> Result<Vec<u8>, String> {
        let (mut out, mut at) = (Vec::new(), 0);
        while at < frame.len() {
            let code = usize::from(frame[at]);
            let end = at + code;
            if code == 0 || end > frame.len() {
                return Err(format!("bad COBS code {code} at {at}"));
            }
            out.extend_from_slice(&frame[at + 1..end]);
            at = end;
            if code < 0xff && at < frame.len() {
                out.push(0);
            }
        }
        Ok(out)
    }

    /// postcard's encoding, as far as the log uses it.
    struct Cursor<'a>(&'a [u8]);

    impl Cursor<'_> {
        fn take(&mut self, n: usize) -> Result<&[u8], String> {
            if self.0.len() < n {
                return Err("body too short".into());
            }
            let (head, rest) = self.0.split_at(n);
            self.0 = rest;
            Ok(head)
        }
        fn varint(&mut self) -> Result<u64, String> {
            let mut value = 0u64;
            for shift in (0..70).step_by(7) {
                let b = self.take(1)?[0];
                value |= u64::from(b & 0x7f) << shift;
                if b & 0x80 == 0 {
                    return Ok(value);
                }
            }
            Err("varint too long".into())
        }
        fn f32(&mut self) -> Result<f32, String> {
            Ok(f32::from_le_bytes(
                self.take(4)?.try_into().map_err(|_| "f32")?,
            ))
        }
        fn f64(&mut self) -> Result<f64, String> {
            Ok(f64::from_le_bytes(
                self.take(8)?.try_into().map_err(|_| "f64")?,
            ))
        }
        fn string(&mut self) -> Result<String, String> {
            let n = self.varint()? as usize;
            String::from_utf8(self.take(n)?.to_vec()).map_err(|e| e.to_string())
        }
        fn option(&mut self) -> Result<Option<u64>, String> {
            match self.take(1)?[0] {
                0 => Ok(None),
                1 => Ok(Some(self.varint()?)),
                b => Err(format!("option tag {b}")),
            }
        }
        fn placement(&mut self) -> Result<([[f32; 3]; 3], [f32; 3]), String> {
            let mut rows = [[0.0f32; 3]; 3];
            for v in rows.iter_mut().flatten() {
                *v = self.f32()?;
            }
            Ok((rows, [self.f32()?, self.f32()?, self.f32()?]))
        }
        fn f64s<const N: usize>(&mut self) -> Result<[f64; N], String> {
            let mut out = [0.0; N];
            for v in &mut out {
                *v = self.f64()?;
            }
            Ok(out)
        }
    }

    fn record(c: &mut Cursor) -> Result<Rec, String> {
        Ok(match c.varint()? {
            0 => {
                let host_us = c.option()?;
                let (seq, time_us) = (c.varint()? as u32, c.varint()?);
                if c.varint()? != 1 {
                    return Err("a reading that is not a wrench".into());
                }
                let mut wrench = [0.0f32; 6];
                for v in &mut wrench {
                    *v = c.f32()?;
                }
                let status = c.varint()? as u16;
                Rec::Sample(Sample {
                    host_us,
                    seq,
                    time_us,
                    wrench,
                    status,
                })
            }
            2 => Rec::Pose(LoggedPose {
                host_us: c.option()?,
                mocap_time: c.f64()?,
                position: c.f64s()?,
                orientation: c.f64s()?,
            }),
            3 => Rec::Sync(c.f64()?, c.f64()?),
            5 => Rec::End(c.varint()?, c.string()?),
            kind => return Err(format!("record kind {kind} in a simulated log")),
        })
    }

    /// Every frame checked (COBS, CRC, the whole body decoded, indices 0, 1, 2, …).
    pub fn parse(bytes: &[u8]) -> Result<Log, String> {
        let Some(body) = bytes.strip_suffix(&[0]) else {
            return Err("the last frame has no delimiter".into());
        };
        let mut bodies = body.split(|&b| b == 0).map(|frame| {
            let mut decoded = cobs_decode(frame)?;
            let at = decoded.len().checked_sub(4).ok_or("frame too short")?;
            let crc = u32::from_le_bytes(decoded[at..].try_into().map_err(|_| "crc")?);
            decoded.truncate(at);
            if crc32c(&decoded) != crc {
                return Err("CRC mismatch".to_string());
            }
            Ok(decoded)
        });
        let first = bodies.next().ok_or("empty")??;
        let mut c = Cursor(&first);
        let header = Header {
            format: c.string()?,
            version: c.varint()?,
            trial: c.string()?,
            sensor_to_tip: c.placement()?,
            marker_to_tip: c.placement()?,
            units: c.string()?,
            provenance: c.string()?,
        };
        if !c.0.is_empty() || header.format != "pegctl demonstration log" || header.version != 1 {
            return Err(format!("not a version 1 header: {header:?}"));
        }
        let mut records = Vec::new();
        for (index, body) in bodies.enumerate() {
            let body = body?;
            let mut c = Cursor(&body);
            if c.varint()? != index as u64 {
                return Err(format!("entry {index} out of order"));
            }
            records.push(record(&mut c)?);
            if !c.0.is_empty() {
                return Err(format!("entry {index} has trailing bytes"));
            }
        }
        Ok(Log { header, records })
    }

    fn transform<A: shared::frames::Frame, B: shared::frames::Frame>(
        (r, o): &([[f32; 3]; 3], [f32; 3]),
    ) -> Transform<A, B> {
        let m = Matrix3::from_fn(|i, j| r[i][j]);
        Transform::new(Rotation3::from_matrix_unchecked(m), Vector3::from(*o))
    }

    impl Header {
        /// The host reader's header in this reader's terms.
        pub fn of(h: &host::record::Header) -> Self {
            let p = |p: &host::record::Placement| (p.rotation, p.origin);
            Self {
                format: h.format.clone(),
                version: u64::from(h.version),
                trial: h.trial.clone(),
                sensor_to_tip: p(&h.sensor_to_tip),
                marker_to_tip: p(&h.marker_to_tip),
                units: h.units.clone(),
                provenance: h.provenance.clone(),
            }
        }

        /// The processing the learner configures from this header's geometry.
        pub fn processing(&self) -> Processing {
            Processing::new(
                transform(&self.sensor_to_tip),
                transform(&self.marker_to_tip),
            )
        }
    }

    impl Rec {
        /// The host reader's record in this reader's terms.
        pub fn of(r: &host::record::Record) -> Self {
            use host::record::Record;
            match r {
                Record::Sample { host_us, sample } => match sample.reading {
                    shared::link::Reading::Wrench(wrench) => Rec::Sample(Sample {
                        host_us: *host_us,
                        seq: sample.seq,
                        time_us: sample.time_us,
                        wrench,
                        status: sample.status.0,
                    }),
                    shared::link::Reading::Gauges(_) => Rec::Other,
                },
                Record::Pose {
                    host_us,
                    mocap_time,
                    position,
                    orientation,
                } => Rec::Pose(LoggedPose {
                    host_us: *host_us,
                    mocap_time: *mocap_time,
                    position: *position,
                    orientation: *orientation,
                }),
                Record::Sync {
                    mocap_time,
                    sensor_time,
                } => Rec::Sync(*mocap_time, *sensor_time),
                Record::End { records, summary } => Rec::End(*records, summary.clone()),
                _ => Rec::Other,
            }
        }
    }

    impl LoggedPose {
        pub fn rotation(&self) -> Rotation3<f64> {
            let [w, x, y, z] = self.orientation;
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)).to_rotation_matrix()
        }
    }

    impl Log {
        pub fn samples(&self) -> Vec<&Sample> {
            (self.records.iter())
                .filter_map(|r| match r {
                    Rec::Sample(s) => Some(s),
                    _ => None,
                })
                .collect()
        }

        pub fn poses(&self) -> Vec<&LoggedPose> {
            (self.records.iter())
                .filter_map(|r| match r {
                    Rec::Pose(p) => Some(p),
                    _ => None,
                })
                .collect()
        }

        pub fn sync(&self) -> Vec<(f64, f64)> {
            (self.records.iter())
                .filter_map(|r| match r {
                    Rec::Sync(a, b) => Some((*a, *b)),
                    _ => None,
                })
                .collect()
        }

        /// The operator's note in the closing record: the peg went in.
        pub fn went_in(&self) -> bool {
            self.records
                .iter()
                .any(|r| matches!(r, Rec::End(_, s) if s.contains("reached true")))
        }

        /// The streams as the format defines them: µs → s, f32 → f64, the quaternion
        /// normalised, the clock map fitted from the sync pairs.
        pub fn raw(&self) -> Result<RawDemonstration, AlignError> {
            let samples = self.samples();
            let poses = self.poses();
            Ok(RawDemonstration {
                wrench_times: samples.iter().map(|s| s.time_us as f64 * 1e-6).collect(),
                wrenches: samples.iter().map(|s| s.wrench.map(f64::from)).collect(),
                pose_times: poses.iter().map(|p| p.mocap_time).collect(),
                poses: poses
                    .iter()
                    .map(|p| Pose {
                        rotation: p.rotation(),
                        position: Vector3::from(p.position),
                    })
                    .collect(),
                clock: ClockMap::fit(&self.sync())?,
            })
        }
    }

    #[test]
    fn the_checksum_is_crc32c() {
        // The CRC-32C check value (the catalogue's, for "123456789").
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
    }
}

#[test]
fn k_is_the_lowest_validation_error_the_smaller_on_a_tie_and_every_fifth_validates() {
    use tools::experiment::teach::{KPoint, chosen_k, validation_split};
    let point = |k, validation_rms| KPoint {
        k,
        bic: 0.0,
        validation_rms,
    };
    assert_eq!(chosen_k(&[]), None);
    let curve = [
        point(15, 0.9),
        point(1, 0.7),
        point(4, 0.7),
        point(8, f64::NAN),
    ];
    assert_eq!(
        chosen_k(&curve),
        Some(1),
        "lowest, the smaller K on a tie, NaN never"
    );
    assert_eq!(chosen_k(&[point(2, 3.0), point(6, 1.0)]), Some(6));
    let (fit, validation) = validation_split(&(0..12).collect::<Vec<_>>());
    assert_eq!(validation, vec![4, 9]);
    assert_eq!(fit, vec![0, 1, 2, 3, 5, 6, 7, 8, 10, 11]);
}
