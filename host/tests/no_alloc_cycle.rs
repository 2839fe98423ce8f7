//! The controller's per-cycle path (`Insertion::step`: supervisor, wrench transform,
//! admittance law, jerk shaping, setpoint) performs no heap allocation once running:
//! counted by a wrapping global allocator over a whole simulated trial, through free
//! space, contact and the search (issue 17, "no allocation in the per-cycle path").
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use host::controller::{
    FeedSchedule, Insertion, InsertionSettings, SearchSettings, SensorSample, Step,
};
use nalgebra::{Isometry3, SMatrix, Translation3, Vector3};
use shared::frames::Wrench;
use shared::gmr::{CellGmr, JointGaussian};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
    let (mut cycles, mut before) = (0u64, 0usize);
    let outcome = loop {
        let depth = start.translation.vector.z - flange.translation.vector.z;
        let fz = ((depth - 2e-3) * 2e4).max(0.0) as f32;
        let sample = Ok(SensorSample {
            wrench: Wrench::new(Vector3::new(0.05 * fz, 0.0, fz), Vector3::zeros()),
            age_us: 1_000,
            status: 0,
        });
        if cycles == 10 {
            before = ALLOCATIONS.load(Ordering::SeqCst); // after the first cycles' set-up
        }
        let (step, _record) = insertion.step(&sample, &flange);
        cycles += 1;
        match step {
            Step::Move(next) => flange = next,
            Step::Done(outcome) => break outcome,
        }
        assert!(cycles < 100_000, "the trial ends");
    };
    let during = ALLOCATIONS.load(Ordering::SeqCst) - before;
    println!(
        "{cycles} cycles: {outcome:?}, depth {:.2} mm",
        insertion.depth() * 1e3
    );
    assert!(cycles > 1000, "a whole trial: {cycles} cycles");
    assert_eq!(outcome, host::controller::Outcome::Timeout);
    assert_eq!(during, 0, "{during} allocations in {cycles} cycles");
}
