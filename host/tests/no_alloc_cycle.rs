//! The controller's per-cycle path (`Insertion::step`: supervisor, wrench transform,
//! admittance law, jerk shaping, setpoint) performs no heap allocation once running:
//! counted by a wrapping global allocator over a whole simulated trial, through free
//! space, contact and the search (issue 17, "no allocation in the per-cycle path").
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking

#[path = "../../shared/tests/alloc_counter/mod.rs"]
mod alloc_counter;

use host::controller::{
    FeedSchedule, Insertion, InsertionSettings, SearchSettings, SensorSample, Step,
};
use nalgebra::{Isometry3, SMatrix, Translation3, Vector3};
use shared::frames::Wrench;
use shared::gmr::{CellGmr, JointGaussian};

#[test]
fn a_whole_trial_steps_without_allocating() {
    let mut a = SMatrix::<f64, 4, 6>::zeros();
    a[(0, 0)] = 1e-4;
    a[(1, 1)] = 1e-4;
    a[(2, 3)] = 0.1;
    a[(3, 4)] = 0.1;
    let gmr = CellGmr::compile(&[JointGaussian::constant_admittance(&a)]).unwrap();
    let start = Isometry3::from(Translation3::new(0.55, 0.0, 0.4));
    let mut settings = InsertionSettings::paper(Isometry3::identity(), 0.06, 2e-3, &start);
    settings.schedule = Some(FeedSchedule::FAST);
    settings.search = Some(SearchSettings::CHAMFER_1MM);
    let mut insertion = Insertion::new(gmr, settings, &start).unwrap();
    // The robot follows the setpoints exactly; the peg meets a spring 2 mm down (the
    // top face, no hole) with a small lateral load: free space, the schedule, contact,
    // the stall and the spiral search run, until the 10 s timeout (1251 cycles).
    let mut flange = start;
    let mut cycle = |flange: &mut Isometry3<f64>| {
        let depth = start.translation.vector.z - flange.translation.vector.z;
        let fz = ((depth - 2e-3) * 2e4).max(0.0) as f32;
        let sample = Ok(SensorSample {
            wrench: Wrench::new(Vector3::new(0.05 * fz, 0.0, fz), Vector3::zeros()),
            age_us: 1_000,
            status: 0,
        });
        match insertion.step(&sample, flange).0 {
            Step::Move(next) => {
                *flange = next;
                None
            }
            Step::Done(outcome) => Some(outcome),
        }
    };
    // The first cycles set up (the trial log's first records); the count starts after.
    for _ in 0..10 {
        assert!(cycle(&mut flange).is_none(), "still running");
    }
    let ((outcome, cycles), during) = alloc_counter::allocations_in(|| {
        let mut cycles = 10u64;
        loop {
            cycles += 1;
            if let Some(outcome) = cycle(&mut flange) {
                break (outcome, cycles);
            }
            assert!(cycles < 100_000, "the trial ends");
        }
    });
    println!(
        "{cycles} cycles: {outcome:?}, depth {:.2} mm",
        insertion.depth() * 1e3
    );
    assert!(cycles > 1000, "a whole trial: {cycles} cycles");
    assert_eq!(outcome, host::controller::Outcome::Timeout);
    assert_eq!(during, 0, "{during} allocations in {cycles} cycles");
}

/// A robot that goes exactly where it is told, reporting each cycle.
struct Follower {
    flange: Isometry3<f64>,
    seq: u32,
}

impl host::controller::Motion for Follower {
    fn start(&mut self) -> Result<host::controller::Reported, host::controller::StopReason> {
        Ok(self.report())
    }
    fn send(&mut self, flange: &Isometry3<f64>) -> Result<(), host::controller::StopReason> {
        self.flange = *flange;
        Ok(())
    }
    fn next(&mut self) -> Result<host::controller::Reported, host::controller::StopReason> {
        self.seq += 1;
        Ok(self.report())
    }
    fn stop(&mut self) {}
    fn finish(&mut self, hold: &Isometry3<f64>) -> Result<(), host::controller::StopReason> {
        self.flange = *hold;
        Ok(())
    }
}

impl Follower {
    fn report(&self) -> host::controller::Reported {
        host::controller::Reported {
            flange: self.flange,
            seq: self.seq,
        }
    }
}

/// The top face 2 mm below the start, as a spring, read through a shared flange.
struct Face {
    start: Isometry3<f64>,
    flange: std::rc::Rc<std::cell::Cell<Isometry3<f64>>>,
}

impl host::controller::SampleSource for Face {
    fn newest(&mut self) -> Result<SensorSample, host::controller::SensorFault> {
        let depth = self.start.translation.vector.z - self.flange.get().translation.vector.z;
        let fz = ((depth - 2e-3) * 2e4).max(0.0) as f32;
        Ok(SensorSample {
            wrench: Wrench::new(Vector3::new(0.05 * fz, 0.0, fz), Vector3::zeros()),
            age_us: 1_000,
            status: 0,
        })
    }
}

/// The trial around the cycle (`run_trial_on`: the sample, the step, the trial log's
/// record, the trace, the timing, the robot) allocates only when it starts and ends: a
/// trial twice as long makes no more allocations.
#[test]
fn a_trial_with_its_log_allocates_the_same_however_long_it_runs() {
    let dir = std::env::temp_dir().join(format!("no-alloc-trial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut a = SMatrix::<f64, 4, 6>::zeros();
    a[(0, 0)] = 1e-4;
    a[(1, 1)] = 1e-4;
    let gmr = CellGmr::compile(&[JointGaussian::constant_admittance(&a)]).unwrap();
    let start = Isometry3::from(Translation3::new(0.55, 0.0, 0.4));
    let run = |timeout: f64, name: &str| {
        let mut settings = InsertionSettings::paper(Isometry3::identity(), 0.06, 2e-3, &start);
        settings.timeout = timeout;
        settings.jam_time = 2.0 * timeout; // presses on the face until the timeout
        let shared = std::rc::Rc::new(std::cell::Cell::new(start));
        let mut face = Face {
            start,
            flange: shared.clone(),
        };
        let mut robot = SharedFollower {
            inner: Follower {
                flange: start,
                seq: 0,
            },
            shared,
        };
        let log = dir.join(format!("{name}.log"));
        let gmr = gmr.clone();
        alloc_counter::allocations_in(|| {
            host::controller::run_trial_on(
                &mut robot,
                &mut face,
                |flange| Insertion::new(gmr, settings, flange),
                name,
                Some(&log),
            )
        })
    };
    let (short, short_allocs) = run(5.0, "t-05");
    let (long, long_allocs) = run(10.0, "t-10");
    println!(
        "{} cycles: {short_allocs} allocations; {} cycles: {long_allocs}",
        short.cycles, long.cycles
    );
    assert_eq!(short.outcome, host::controller::Outcome::Timeout);
    assert_eq!(long.outcome, host::controller::Outcome::Timeout);
    assert!(
        long.cycles > short.cycles + 500,
        "{} vs {}",
        long.cycles,
        short.cycles
    );
    assert!(short.log_error.is_none() && long.log_error.is_none());
    // One allocation a cycle would add over 600; the set-up and the end's text (a
    // formatted summary, which may reallocate once more or less) make a dozen or so.
    assert!(
        long_allocs <= short_allocs && long_allocs < 40,
        "allocations grew with the trial's length: {short_allocs} → {long_allocs}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// [`Follower`], publishing where it is for [`Face`].
struct SharedFollower {
    inner: Follower,
    shared: std::rc::Rc<std::cell::Cell<Isometry3<f64>>>,
}

impl host::controller::Motion for SharedFollower {
    fn start(&mut self) -> Result<host::controller::Reported, host::controller::StopReason> {
        self.inner.start()
    }
    fn send(&mut self, flange: &Isometry3<f64>) -> Result<(), host::controller::StopReason> {
        self.shared.set(*flange);
        self.inner.send(flange)
    }
    fn next(&mut self) -> Result<host::controller::Reported, host::controller::StopReason> {
        self.inner.next()
    }
    fn stop(&mut self) {}
    fn finish(&mut self, hold: &Isometry3<f64>) -> Result<(), host::controller::StopReason> {
        self.inner.finish(hold)
    }
}
