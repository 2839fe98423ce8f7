//! The cell file (`pegctl demo --cell`): the shipped files are the compiled-in cell to
//! the bit, and a bad file is refused with the key (and line) named; the misalignment
//! draws and their capture shares.
use std::time::Duration;

use rand::SeedableRng;
use rand::rngs::StdRng;
use tools::cell::cell_file::{SHIPPED, VirtualCell};
use tools::cell::misalignment::CONDITIONS;
use tools::cell::misalignment::{Misalignment, MisalignmentDraw};
use tools::cell::physics::geometry::Geometry;
use tools::cell::physics::sim::{ArmStructure, JointParams};
use tools::cell::robot::{
    ARM_CALIBRATED, ARM_DAMPING_RANGE, ARM_STIFFNESS_RANGE, RobotProfile, lr_mate_structure,
};
use tools::experiment::demo::capture_range;
use tools::experiment::trials::misalignment;

const J519: &str = include_str!("../cells/j519.toml");
const PAPER: &str = include_str!("../cells/paper.toml");

fn error(text: &str) -> String {
    match VirtualCell::parse(text, "cell.toml") {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn the_shipped_files_are_the_compiled_in_cell() {
    let paper = VirtualCell::shipped("paper").expect("paper.toml parses");
    assert_eq!(paper, VirtualCell::compiled(RobotProfile::paper()));
    assert_eq!(
        paper,
        VirtualCell::compiled(tools::experiment::demo::default_robot())
    );
    let j519 = VirtualCell::shipped("j519").expect("j519.toml parses");
    assert_eq!(
        j519,
        VirtualCell::compiled(RobotProfile::j519(Duration::from_millis(8)))
    );
    let stiff = VirtualCell::shipped("stiff").expect("stiff.toml parses");
    assert_eq!(stiff, VirtualCell::stiff());
    // To the bit, not within a tolerance.
    assert_eq!(
        paper.physics,
        tools::experiment::demo::default_robot().physics()
    );
    assert_eq!(j519.conditions, CONDITIONS);
    assert_eq!(j519.draw, MisalignmentDraw::PerAxis);
    // The paper's chamfered peg, in the file and in the code's default.
    assert_eq!(j519.physics.geometry.peg_chamfer, 1e-3);
    assert_eq!(Geometry::default().peg_chamfer, 1e-3);
    assert_eq!(SHIPPED.len(), 3);
    assert!(VirtualCell::shipped("kuka").is_err());
    // Every cell's flange–peg chain is the sensor and the peg; behind it the LR Mate's
    // calibrated structure on paper and j519, the survey's stiff arm on stiff, whose
    // chain in all is today's stiff one.
    let g = Geometry::default();
    let calibrated = lr_mate_structure(ARM_CALIBRATED.0, ARM_CALIBRATED.1);
    for cell in [&paper, &j519, &stiff] {
        assert_eq!(cell.physics.joint, JointParams::sensor_and_peg(&g));
    }
    assert_eq!(paper.physics.structure, calibrated);
    assert_eq!(j519.physics.structure, calibrated);
    assert_eq!(stiff.physics.structure, ArmStructure::STIFF);
    // (`the_profiles_chains_are_the_sourced_series_stiffnesses` holds the stiff chain to
    // its sourced sums.)
    let behind = stiff.physics.joint.behind(&stiff.physics.structure);
    assert_eq!(behind, JointParams::stiff_chain(&g));
    assert!(matches!(stiff.robot, RobotProfile::J519 { .. }));
    // The calibrated stiffness and damping inside their sourced ranges.
    assert!((ARM_STIFFNESS_RANGE[0]..=ARM_STIFFNESS_RANGE[1]).contains(&calibrated.lateral));
    assert!((ARM_DAMPING_RANGE[0]..=ARM_DAMPING_RANGE[1]).contains(&calibrated.damping_ratio));
}

#[test]
fn a_four_ms_j519_and_a_radial_draw_parse() {
    let text = J519
        .replace("cycle_ms = 8 ", "cycle_ms = 4 ")
        .replace("draw = \"per-axis\"", "draw = \"radial\"")
        .replace("stiffness_n_m = 5e6 ", "stiffness_n_m = 2000000 ");
    let cell = VirtualCell::parse(&text, "cell.toml").expect("valid");
    assert_eq!(cell.robot, RobotProfile::j519(Duration::from_millis(4)));
    assert_eq!(cell.draw, MisalignmentDraw::Radial);
    // An integer is a number of N/m too.
    assert_eq!(cell.physics.contact.stiffness, 2e6);
}

#[test]
fn an_unknown_key_a_wrong_type_and_a_missing_key_are_named() {
    let unknown = J519.replace("friction = 0.3", "friction = 0.3\nfricton = 0.4");
    let e = error(&unknown);
    assert!(e.contains("unknown field") && e.contains("fricton"), "{e}");
    assert!(e.contains("line"), "the line is shown: {e}");
    let table = J519.replace("[servo]", "[servvo]");
    assert!(error(&table).contains("servvo"), "{}", error(&table));
    let typed = J519.replace(
        "lateral_n_m = 15407967.026248772",
        "lateral_n_m = \"stiff\"",
    );
    let e = error(&typed);
    assert!(e.contains("lateral_n_m") && e.contains("line"), "{e}");
    let missing = J519.replace("substep_us = 50.0", "");
    assert!(
        error(&missing).contains("substep_us"),
        "{}",
        error(&missing)
    );
    let profile = J519.replace("profile = \"j519\"", "profile = \"kuka\"");
    assert!(error(&profile).contains("kuka"), "{}", error(&profile));
    let draw = J519.replace("draw = \"per-axis\"", "draw = \"gaussian\"");
    assert!(error(&draw).contains("gaussian"), "{}", error(&draw));
    let inline = J519.replace("tilt_deg = 3.0 }", "tilt_deg = 3.0, yaw_deg = 1.0 }");
    assert!(error(&inline).contains("yaw_deg"), "{}", error(&inline));
}

#[test]
fn a_negative_stiffness_nan_and_other_bad_values_are_each_named_with_their_line() {
    let negative = J519.replace("axial_n_m = 39700.0 ", "axial_n_m = -39700.0 ");
    let e = error(&negative);
    assert!(
        e.contains("structure.axial_n_m (line") && e.contains("must be positive"),
        "{e}"
    );
    let line = J519
        .lines()
        .position(|l| l.starts_with("axial_n_m = 39700.0"))
        .map(|n| n + 1);
    assert!(e.contains(&format!("line {}", line.unwrap_or(0))), "{e}");
    let mount = J519.replace(
        "axial_n_m = 83845151.03436327",
        "axial_n_m = -83845151.03436327",
    );
    assert!(
        error(&mount).contains("mount.axial_n_m"),
        "{}",
        error(&mount)
    );
    // A rigid arm is `inf`; a NaN stiffness, a NaN damping ratio or a negative link mass
    // is not an arm.
    let rigid = J519.replace("tilt_nm_rad = 480.37 ", "tilt_nm_rad = inf ");
    assert!(VirtualCell::parse(&rigid, "cell.toml").is_ok());
    let arm = J519
        .replace("tilt_nm_rad = 480.37 ", "tilt_nm_rad = nan ")
        .replace("damping_ratio = 0.0262 ", "damping_ratio = nan ")
        .replace("link_mass_kg = 0.0733", "link_mass_kg = -0.0733");
    let e = error(&arm);
    for key in [
        "structure.tilt_nm_rad",
        "structure.damping_ratio",
        "structure.link_mass_kg",
    ] {
        assert!(e.contains(key), "{key} not in {e}");
    }
    let nan = J519.replace("friction = 0.3", "friction = nan");
    let e = error(&nan);
    assert!(
        e.contains("contact.friction") && e.contains("finite"),
        "{e}"
    );
    let inf = J519.replace("stiffness_n_m = 5e6 ", "stiffness_n_m = inf ");
    assert!(
        error(&inf).contains("contact.stiffness_n_m"),
        "{}",
        error(&inf)
    );
    let many = J519
        .replace("hole_diameter_mm = 25.400", "hole_diameter_mm = 25.300")
        .replace("hole_depth_mm = 30.0", "hole_depth_mm = 15.0")
        .replace("latency_ms = 16.0", "latency_ms = -1.0")
        .replace("substep_us = 50.0", "substep_us = 500.0")
        .replace("gauge_noise_counts = 3.8", "gauge_noise_counts = -1")
        .replace("cycle_ms = 8 ", "cycle_ms = 6 ")
        .replace("d = { offset_mm = 2.0", "d = { offset_mm = -2.0")
        .replace(
            "c = { offset_mm = 1.0, tilt_deg = 3.0 }",
            "c = { offset_mm = 1.0, tilt_deg = nan }",
        );
    let e = error(&many);
    for key in [
        "geometry.hole_diameter_mm",
        "geometry.hole_depth_mm",
        "servo.latency_ms",
        "integration.substep_us",
        "sensor.gauge_noise_counts",
        "robot.cycle_ms",
        "misalignment.d.offset_mm",
        "misalignment.c.tilt_deg",
    ] {
        assert!(e.contains(key), "{key} not in {e}");
    }
    let paper_cycle = include_str!("../cells/paper.toml")
        .replace("profile = \"paper\"", "profile = \"paper\"\ncycle_ms = 8");
    assert!(
        error(&paper_cycle).contains("robot.cycle_ms"),
        "{}",
        error(&paper_cycle)
    );
    let no_cycle = J519.replace("cycle_ms = 8 ", "# cycle_ms = 8 ");
    assert!(
        error(&no_cycle).contains("cycle_ms"),
        "{}",
        error(&no_cycle)
    );
    let chamfer = J519.replace("peg_chamfer_mm = 1.0", "peg_chamfer_mm = 13.0");
    assert!(
        error(&chamfer).contains("geometry.peg_chamfer_mm"),
        "{}",
        error(&chamfer)
    );
    let not_toml = "[robot\nprofile = 1";
    assert!(VirtualCell::parse(not_toml, "x.toml").is_err());
    let missing_file = VirtualCell::load(std::path::Path::new("/nonexistent/cell.toml"));
    assert!(missing_file.is_err());
}

#[test]
fn the_per_axis_draw_is_the_one_the_table_always_drew() {
    for k in 0..50 {
        let mut rng = StdRng::seed_from_u64(1u64.wrapping_mul(1_000_003).wrapping_add(k));
        let old = Misalignment::draw(2e-3, 3f64.to_radians(), &mut rng);
        let new = misalignment(1, k, 2e-3, 3f64.to_radians(), MisalignmentDraw::PerAxis);
        assert_eq!(old, new);
    }
}

#[test]
fn the_radial_draw_fills_the_disc_and_the_cone_uniformly() {
    let (r, t) = (2e-3, 3f64.to_radians());
    let n = 20_000;
    let draws: Vec<_> = (0..n)
        .map(|k| misalignment(7, k, r, t, MisalignmentDraw::Radial))
        .collect();
    assert!(draws.iter().all(|m| m.radial() <= r + 1e-15));
    assert!(draws.iter().all(|m| m.tilt_angle() <= t + 1e-12));
    // Uniform over the disc: the inner half radius holds a quarter.
    let inner = draws.iter().filter(|m| m.radial() <= r / 2.0).count() as f64 / n as f64;
    assert!((inner - 0.25).abs() < 0.015, "{inner}");
    // Uniform over the cone: 1 − cos α is uniform, so half the draws lie within the
    // angle whose 1 − cos is half the bound's.
    let half = (1.0 - 0.5 * (1.0 - t.cos())).acos();
    let within = draws.iter().filter(|m| m.tilt_angle() <= half).count() as f64 / n as f64;
    assert!((within - 0.5).abs() < 0.015, "{within}");
    // Every direction: the mean offset and tilt vanish.
    let mean = |f: &dyn Fn(&Misalignment) -> f64| draws.iter().map(f).sum::<f64>() / n as f64;
    assert!(mean(&|m| m.offset[0]).abs() < 0.02 * r);
    assert!(mean(&|m| m.offset[1]).abs() < 0.02 * r);
    assert!(mean(&|m| m.tilt[0]).abs() < 0.02 * t);
    assert!(mean(&|m| m.tilt[1]).abs() < 0.02 * t);
}

#[test]
fn the_capture_shares_match_a_monte_carlo_and_the_issues_figures() {
    let g = Geometry::default();
    let capture = capture_range(&g);
    assert!((capture - 2.015e-3).abs() < 1e-12, "{capture}");
    let sharp = capture_range(&Geometry {
        peg_chamfer: 0.0,
        ..g
    });
    let per_axis = MisalignmentDraw::PerAxis;
    // Issue 15: sharp peg 80.5 % at ±1 mm, 20 % at ±2 mm; chamfered 100 % and 80 %.
    assert!((per_axis.share_within(1e-3, sharp) - 0.805).abs() < 0.002);
    assert!((per_axis.share_within(2e-3, sharp) - 0.202).abs() < 0.002);
    assert_eq!(per_axis.share_within(1e-3, capture), 1.0);
    assert!((per_axis.share_within(2e-3, capture) - 0.80).abs() < 0.01);
    assert_eq!(MisalignmentDraw::Radial.share_within(2e-3, capture), 1.0);
    assert!((MisalignmentDraw::Radial.share_within(2e-3, 1e-3) - 0.25).abs() < 1e-12);
    for draw in [MisalignmentDraw::PerAxis, MisalignmentDraw::Radial] {
        for (r, c) in [(2e-3, sharp), (2e-3, 2.5e-3), (1e-3, 0.5e-3)] {
            let n = 20_000;
            let inside = (0..n)
                .filter(|&k| misalignment(3, k, r, 0.0, draw).radial() <= c)
                .count() as f64
                / n as f64;
            let exact = draw.share_within(r, c);
            assert!(
                (inside - exact).abs() < 0.012,
                "{draw:?} r {r} c {c}: {inside} against {exact}"
            );
        }
    }
}

#[test]
fn the_paper_arm_is_read_from_its_table_and_required_only_there() {
    let lighter = PAPER.replace("mass_kg = 10.0 ", "mass_kg = 2.5 ");
    let cell = VirtualCell::parse(&lighter, "cell.toml").expect("valid");
    match cell.robot {
        RobotProfile::Paper(arm) => assert_eq!(arm.mass, 2.5),
        other => panic!("not the paper profile: {other:?}"),
    }
    let arm_start = PAPER.find("[arm]").expect("an [arm] table");
    let arm_end = PAPER[arm_start..].find("\n\n").expect("its end") + arm_start;
    let without = format!("{}{}", &PAPER[..arm_start], &PAPER[arm_end..]);
    assert!(error(&without).contains("[arm]"), "{}", error(&without));
    let with = J519.replace(
        "[geometry]",
        &format!("{}\n\n[geometry]", &PAPER[arm_start..arm_end]),
    );
    assert!(error(&with).contains("arm"), "{}", error(&with));
    let light = PAPER.replace("mass_kg = 10.0 ", "mass_kg = 0.3 ");
    assert!(error(&light).contains("diverges"), "{}", error(&light));
    let negative = PAPER.replace("mass_kg = 10.0 ", "mass_kg = -1.0 ");
    assert!(
        error(&negative).contains("arm.mass_kg"),
        "{}",
        error(&negative)
    );
}
