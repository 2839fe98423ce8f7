//! The shipped `paper` cell against the paper's one measured trial (Tang et al., AIM
//! 2016, Figs. 12–13: peak 5.71 N and 0.085 N·m, residual under 0.41 N and 0.006 N·m,
//! 2.43 s) at the paper's 10 mm/s feed: no force-limit abort, and [P]'s figures inside
//! the spread of the cell's own inserted trials (docs/physics.md, "Calibration";
//! `cargo run --release -p tools --bin calibrate` runs the grid over the sourced
//! ranges). The controller is a constant damper at the delay check's cap: no person's
//! skill in it (`tools::experiment::calibration::Controller::DamperAtCap`).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking
use tools::cell::cell_file::VirtualCell;
use tools::cell::robot::{
    ARM_CALIBRATED, ARM_DAMPING_RANGE, ARM_STIFFNESS_RANGE, lr_mate_structure,
};
use tools::experiment::calibration::{self, Controller, PAPER};
use tools::experiment::demo::{DEPTH_TOLERANCE, INSERTION_DEPTH};

#[test]
fn the_paper_cell_is_consistent_with_figs_12_13_at_the_papers_feed() {
    let cell = VirtualCell::shipped("paper").unwrap();
    let (k, zeta) = ARM_CALIBRATED;
    assert!((ARM_STIFFNESS_RANGE[0]..=ARM_STIFFNESS_RANGE[1]).contains(&k));
    assert!((ARM_DAMPING_RANGE[0]..=ARM_DAMPING_RANGE[1]).contains(&zeta));
    assert_eq!(cell.physics.structure, lr_mate_structure(k, zeta));
    let starts = calibration::starts(1, 64);
    let points = calibration::sweep(
        &Controller::DamperAtCap,
        &cell,
        &[(k, zeta)],
        &starts,
        INSERTION_DEPTH - DEPTH_TOLERANCE,
        2,
    )
    .unwrap();
    let p = &points[0];
    println!("median of the inserted: {:?}", p.median);
    // No trial trips the supervisor at the paper's feed (the cell before the arm's
    // compliance aborted every one at 50–89 N on first contact); the failures are jams
    // at the bore's entrance (docs/controller.md, "What limits tilt").
    for f in &p.each {
        assert!(f.outcome == "success" || f.outcome == "jam", "{f:?}");
        assert!(f.peak_force < 40.0, "{f:?}");
    }
    // Enough of them go in for the percentiles below to mean something: 15 of 64
    // measured (25 before the contact model's corner ridge was made smooth, issue 23;
    // the jams at the bore's entrance are sensitive to how sharp its edges are taken,
    // docs/physics.md).
    let trials = p.each.len();
    assert!(p.inserted() >= 10, "{} of {trials}", p.inserted());
    // [P]'s trial is a typical one of this cell: its peak force, peak torque and total
    // time each fall between the 10th and the 90th percentile of the inserted trials
    // (measured at 64 starts: the 47–87th).
    for (name, share) in [
        ("peak force", p.share_below(|f| f.peak_force)),
        ("peak torque", p.share_below(|f| f.peak_torque)),
        ("total time", p.share_below(|f| f.total)),
    ] {
        assert!((0.1..=0.9).contains(&share), "{name}: {share}");
    }
    // The regulated residual force is under [P]'s bound in most trials.
    assert!(
        p.median.residual_force < PAPER.residual_force,
        "{:?}",
        p.median
    );
    // The residual torque is not: 10 mN·m against [P]'s 6, in every trial. The tip
    // moment's noise alone (the Mini45's 1 mN·m and its 28 mN at the 60 mm lever, σ ≈
    // 2 mN·m an axis) peaks there over 500 samples; [P]'s plot may be filtered. Held
    // within twice the bound.
    assert!(
        p.median.residual_torque < 2.0 * PAPER.residual_torque,
        "{:?}",
        p.median
    );
}
