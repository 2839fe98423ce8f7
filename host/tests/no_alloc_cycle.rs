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
