//! The contact physics gains no energy in the two configurations that flung the peg
//! out of the hole in insertion trials on the compliant mount (`JointParams::soft()`,
//! `pegctl demo`'s Table I): a tilted tip rim crossing the bore's entrance edge, and a
//! peg wedged across the bore in two-point contact 50 µm deep. Both states are the
//! ones recorded just before a blow-up (docs/physics.md, "Blow-ups in corner and
//! wedge contacts").
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use tools::cell::physics::contact::ContactModel;
use tools::cell::physics::geometry::Geometry;
use tools::cell::physics::sim::{Cell, CellConfig, JointParams};

fn pose(t: [f64; 3], q: [f64; 4]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2])),
    )
}

/// The deepest point of the peg's tip rim in the hole's material, by brute force
/// (`n` angles): (depth m, angle rad).
fn deepest_rim_point(model: &ContactModel, peg: &Isometry3<f64>, n: usize) -> (f64, f64) {
    let r = model.geometry().peg_diameter / 2.0;
    (0..n)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / n as f64;
            let p = peg * Point3::new(r * a.cos(), r * a.sin(), 0.0);
            (-model.hole_distance(&p.coords), a)
        })
        .fold((f64::NEG_INFINITY, 0.0), |best, x| {
            if x.0 > best.0 { x } else { best }
        })
}

/// A peg tilted 4.6° whose tip rim runs from 2.1 mm deep in the bore up to the
/// chamfer, crossing the bore's entrance edge (1 mm down) on one side: there the
/// depth along the rim is a ridge with a kink (the smaller of the wall's and the
/// chamfer's distances), 0.2 rad wide, between two of the 16 samples. The parabola
/// through the samples put it 11 µm clear, the full search skipped it, and the
/// contact appeared 57 µm deep (285 N) once a re-find tripped over it. Now the
/// full search finds it, as deep as the brute force does; at this pose and as the
/// peg is lowered through the crossing and turned about its axis.
#[test]
fn a_rim_crossing_the_entrance_edge_is_found_at_its_true_depth() {
    // The recorded pose is a sharp peg's (the tip rim is its side's edge).
    let model = ContactModel::new(Geometry {
        peg_chamfer: 0.0,
        ..Geometry::default()
    });
    let recorded = pose(
        [
            -0.000_453_634_813_549_487_83,
            -4.704_854_171_974_756_6e-5,
            -0.001_081_679_096_398_488_5,
        ],
        [
            -0.006_695_362_091_162_771,
            0.040_024_383_595_652_49,
            0.000_202_364_749_606_904_56,
            0.999_176_250_664_773,
        ],
    );
    let mut checked = 0;
    for step in 0..40 {
        for turn in 0..8 {
            let peg = Isometry3::from_parts(
                Translation3::new(0.0, 0.0, -1e-6 * step as f64),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn as f64 * 0.1),
            ) * recorded;
            let (truth, angle) = deepest_rim_point(&model, &peg, 20_000);
            if truth <= 1e-6 {
                continue;
            }
            let mut found = Vec::new();
            model.contacts(&peg, &mut found);
            let deepest = found
                .iter()
                .map(|c| c.depth)
                .fold(f64::NEG_INFINITY, f64::max);
            assert!(
                (deepest - truth).abs() < 0.1e-6,
                "step {step}, turn {turn}: the rim is {:.3} µm deep at {angle:.4} rad; the \
                 full search found {:.3} µm ({} contacts)",
                truth * 1e6,
                deepest * 1e6,
                found.len()
            );
            checked += 1;
        }
    }
    assert!(
        checked > 100,
        "the poses reach the crossing ({checked} checked)"
    );
}

/// A peg wedged across the bore 3.6 mm down, tilted 2.75° by a mount tilted 3.1°:
/// the tip rim on one wall and the entrance edge on the other, each 48–49 µm deep
/// (about 250 N, Hunt–Crossley damping 1.5·k·α·δ ≈ 370 N·s/m each). On the 50 µm
/// substep the explicit damping of the two stacked contacts, on the peg's 20–30 g
/// at its tip, exceeded what the integrator carries: a period-2 oscillation grew in
/// 0.6 s until the peg left the hole at metres per second. Held there for 1 s, it now
/// stays wedged: the energy never rises above its start, the sensor's force stays
/// under 50 N and the tip within 0.1 mm of where it was.
#[test]
fn a_peg_wedged_in_two_point_contact_stays_put_with_bounded_energy() {
    let config = CellConfig {
        joint: JointParams::soft(),
        ..CellConfig::default()
    };
    let mount = pose(
        [
            -0.001_253_381_249_098_376,
            0.003_740_050_595_087_727,
            0.055_286_383_446_738_59,
        ],
        [
            -0.026_569_349_492_286_65,
            -0.008_186_864_410_186_97,
            -0.000_776_680_042_718_434_4,
            0.999_613_146_015_200_3,
        ],
    );
    let peg = pose(
        [
            2.550_595_683_299_873_2e-5,
            -7.341_761_799_588_373e-5,
            -0.003_648_658_714_417_201_5,
        ],
        [
            -0.022_957_384_528_948_372,
            -0.007_087_474_100_552_19,
            -0.000_423_822_540_732_420_9,
            0.999_711_231_596_639_5,
        ],
    );
    let mut cell = Cell::new(config, mount);
    cell.place_peg(peg, Vector3::zeros(), Vector3::zeros());
    cell.advance(5e-5);
    let start = cell.energy();
    assert_eq!(cell.contacts().len(), 2, "two-point contact");
    let deepest = cell
        .contacts()
        .iter()
        .map(|c| c.contact.depth)
        .fold(0.0, f64::max);
    assert!(deepest > 40e-6, "deep contacts: {:.1} µm", deepest * 1e6);
    let (mut peak_energy, mut peak_force) = (start, 0.0f64);
    for _ in 0..125 {
        cell.command_mount(mount);
        cell.advance(0.008);
        let w = cell.sensor_wrench();
        peak_force = peak_force.max((w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt());
        peak_energy = peak_energy.max(cell.energy());
    }
    let moved = (cell.peg_pose().translation.vector - peg.translation.vector).norm();
    eprintln!(
        "energy {:.4} J at the start, peak {:.4} J; peak sensor force {peak_force:.1} N; \
         the tip moved {:.1} µm",
        start,
        peak_energy,
        moved * 1e6
    );
    assert!(
        peak_energy <= start * 1.001,
        "energy rose: {start} -> {peak_energy} J"
    );
    assert!(peak_force < 50.0, "sensor force {peak_force:.1} N");
    assert!(moved < 1e-4, "the peg moved {:.1} mm", moved * 1e3);
}
