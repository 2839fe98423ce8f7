//! The virtual cell in a file (`pegctl demo --cell FILE`): every parameter of the
//! physics, the robot profile and Table I's misalignment draws, in TOML, in the units a
//! drawing or a datasheet gives (mm, µm, ms, deg, N/m, N·m/rad), each unit in the key's
//! name. As strict as `pegctl run`'s file, and checked by the same code
//! (`host::config_file`): every table and key is required, unknown keys are refused, toml's own errors name the key and show
//! the line, and every value is checked before anything runs, each problem as
//! `table.key (line n): problem`. The defaults ship as `tools/cells/paper.toml`,
//! `tools/cells/j519.toml` and `tools/cells/stiff.toml` ([`SHIPPED`]), compiled in, so
//! `--robot` works from any directory; a test holds them to [`VirtualCell::compiled`]
//! and [`VirtualCell::stiff`].

use std::path::Path;
use std::time::Duration;

use host::config_file::{self, Checks, ConfigFileError};
use serde::Deserialize;

use crate::cell::misalignment::MisalignmentDraw;
use crate::cell::misalignment::{CONDITIONS, Condition};
use crate::cell::physics::arm::VelocityPi;
use crate::cell::physics::geometry::Geometry;
use crate::cell::physics::sim::{
    ArmStructure, CellConfig, ContactParams, JointParams, ServoParams,
};
use crate::cell::robot::RobotProfile;

/// The shipped cell files, by the `--robot` name that picks them.
pub const SHIPPED: [(&str, &str); 3] = [
    ("paper", include_str!("../../cells/paper.toml")),
    ("j519", include_str!("../../cells/j519.toml")),
    ("stiff", include_str!("../../cells/stiff.toml")),
];

/// The insertion depth the trials run to, mm (`InsertionSettings::paper`): the bore must
/// be deeper.
const INSERTION_DEPTH_MM: f64 = 20.0;

/// Everything a virtual-cell run is defined by, in SI inside.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VirtualCell {
    /// The physics.
    pub physics: CellConfig,
    /// What turns the controller's twist into motion.
    pub robot: RobotProfile,
    /// How the starts of Table I's conditions are drawn.
    pub draw: MisalignmentDraw,
    /// Table I's four conditions, (a) to (d), and (e) beyond the paper, with this
    /// cell's bounds.
    pub conditions: [Condition; 5],
}

impl VirtualCell {
    /// The compiled-in cell for `robot`: its default physics, the chain behind the LR
    /// Mate's calibrated structure ([`RobotProfile::physics`]), Table I's bounds
    /// ([`CONDITIONS`]) drawn per axis.
    pub fn compiled(robot: RobotProfile) -> Self {
        Self {
            physics: robot.physics(),
            robot,
            draw: MisalignmentDraw::PerAxis,
            conditions: CONDITIONS,
        }
    }

    /// The pessimistic compiled-in cell: `j519` at 8 ms with the survey's stiff arm
    /// ([`ArmStructure::STIFF`]) in place of the calibrated one.
    pub fn stiff() -> Self {
        let mut cell = Self::compiled(RobotProfile::j519(Duration::from_millis(8)));
        cell.physics.structure = ArmStructure::STIFF;
        cell
    }

    /// The shipped cell named `name` (`"paper"`, `"j519"` or `"stiff"`).
    pub fn shipped(name: &str) -> Result<Self, ConfigFileError> {
        let (file, text) =
            SHIPPED
                .iter()
                .find(|(n, _)| *n == name)
                .ok_or_else(|| ConfigFileError::Parse {
                    path: format!("--robot {name}"),
                    message: format!(
                        "no shipped cell of that name (one of: {})",
                        SHIPPED.map(|(n, _)| n).join(", ")
                    ),
                })?;
        Self::parse(text, &format!("tools/cells/{file}.toml"))
    }

    /// Reads and checks a cell file.
    pub fn load(path: &Path) -> Result<Self, ConfigFileError> {
        let text = config_file::read(path)?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and checks cell-file text; `name` labels errors.
    pub fn parse(text: &str, name: &str) -> Result<Self, ConfigFileError> {
        let file: CellFile = config_file::parse(text, name)?;
        file.problems().finish_with_lines(name, text)?;
        Ok(file.to_cell())
    }
}

/// The file as written.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct CellFile {
    robot: RobotSection,
    /// The paper profile's arm: required for `paper`, refused for `j519`.
    #[serde(default)]
    arm: Option<ArmSection>,
    geometry: GeometrySection,
    contact: ContactSection,
    structure: StructureSection,
    mount: MountSection,
    servo: ServoSection,
    dynamics: DynamicsSection,
    sensor: SensorSection,
    integration: IntegrationSection,
    misalignment: MisalignmentSection,
}

/// `[robot]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotSection {
    /// `"paper"` or `"j519"`.
    profile: ProfileName,
    /// j519 only: the Stream Motion cycle, 8 or 4 ms.
    #[serde(default)]
    cycle_ms: Option<u64>,
}

/// `[arm]`: the paper profile's arm end under its velocity PI (`tools::cell::robot::paper_arm`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct ArmSection {
    cycle_ms: f64,
    mass_kg: f64,
    inertia_kg_m2: f64,
    kp_linear_n_s_m: f64,
    kp_angular_nm_s_rad: f64,
    ki_linear_n_m: f64,
    ki_angular_nm_rad: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
enum ProfileName {
    Paper,
    J519,
}

/// `[geometry]`, mm.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct GeometrySection {
    peg_diameter_mm: f64,
    hole_diameter_mm: f64,
    peg_chamfer_mm: f64,
    hole_chamfer_mm: f64,
    peg_length_mm: f64,
    hole_depth_mm: f64,
}

/// `[contact]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct ContactSection {
    stiffness_n_m: f64,
    hunt_crossley_s_m: f64,
    friction: f64,
    tangential_stiffness_n_m: f64,
}

/// `[structure]`: the arm between its motor side and the flange.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct StructureSection {
    lateral_n_m: f64,
    axial_n_m: f64,
    tilt_nm_rad: f64,
    twist_nm_rad: f64,
    damping_ratio: f64,
    link_mass_kg: f64,
}

/// `[mount]`: flange to peg.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct MountSection {
    lateral_n_m: f64,
    axial_n_m: f64,
    tilt_nm_rad: f64,
    twist_nm_rad: f64,
    damping_ratio: f64,
}

/// `[servo]`: the robot's position servo.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct ServoSection {
    latency_ms: f64,
    bandwidth_hz: f64,
}

/// `[dynamics]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct DynamicsSection {
    peg_mass_kg: f64,
    gravity_m_s2: f64,
}

/// `[sensor]`: the virtual Mini45.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct SensorSection {
    gauge_noise_counts: f64,
}

/// `[integration]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct IntegrationSection {
    substep_us: f64,
}

/// `[misalignment]`: the draw, Table I's four conditions and (e) beyond the paper.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct MisalignmentSection {
    draw: DrawName,
    a: Bounds,
    b: Bounds,
    c: Bounds,
    d: Bounds,
    e: Bounds,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum DrawName {
    PerAxis,
    Radial,
}

/// One condition's bounds.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct Bounds {
    offset_mm: f64,
    tilt_deg: f64,
}

/// The substep range accepted, µs: above 100 the explicit integration of the contact
/// springs is not stable (sim.rs); below 1 a trial takes hours.
const SUBSTEP_US: (f64, f64) = (1.0, 100.0);
/// The longest servo latency accepted, ms.
const MAX_LATENCY_MS: f64 = 1_000.0;
/// The largest tilt bound accepted, deg.
const MAX_TILT_DEG: f64 = 45.0;

impl CellFile {
    /// Every value that parses but cannot be used, as `(table.key, problem)`.
    fn problems(&self) -> Checks {
        let mut c = Checks::default();
        let r = &self.robot;
        match (r.profile, r.cycle_ms) {
            (ProfileName::J519, Some(8 | 4)) | (ProfileName::Paper, None) => {}
            (ProfileName::J519, Some(ms)) => c.fail(
                "robot.cycle_ms",
                format!("must be 8 or 4 for j519, got {ms}"),
            ),
            (ProfileName::J519, None) => c.fail(
                "robot.profile",
                "j519 needs robot.cycle_ms (8 or 4), the Stream Motion cycle",
            ),
            (ProfileName::Paper, Some(_)) => c.fail(
                "robot.cycle_ms",
                "only for j519: the paper profile's velocity loop has its own cycle",
            ),
        }
        match (r.profile, &self.arm) {
            (ProfileName::Paper, Some(a)) => {
                c.positive("arm.cycle_ms", a.cycle_ms);
                c.positive("arm.mass_kg", a.mass_kg);
                c.positive("arm.inertia_kg_m2", a.inertia_kg_m2);
                c.non_negative("arm.kp_linear_n_s_m", a.kp_linear_n_s_m);
                c.non_negative("arm.kp_angular_nm_s_rad", a.kp_angular_nm_s_rad);
                c.non_negative("arm.ki_linear_n_m", a.ki_linear_n_m);
                c.non_negative("arm.ki_angular_nm_rad", a.ki_angular_nm_rad);
                let hold = a.cycle_ms / 1e3;
                if a.kp_linear_n_s_m * hold / a.mass_kg >= 2.0
                    || a.kp_angular_nm_s_rad * hold / a.inertia_kg_m2 >= 2.0
                {
                    c.fail(
                        "arm.mass_kg",
                        "with these K_P and cycle the velocity loop diverges under its hold (K_P·T/M must stay below 2, and K_P·T/J in rotation)",
                    );
                }
            }
            (ProfileName::Paper, None) => c.fail("robot.profile", "paper needs an [arm] table"),
            (ProfileName::J519, Some(_)) => c.fail(
                "arm",
                "only for paper: a Stream Motion robot's arm is its position servo ([servo])",
            ),
            (ProfileName::J519, None) => {}
        }
        let g = &self.geometry;
        let peg = c.positive("geometry.peg_diameter_mm", g.peg_diameter_mm);
        let hole = c.positive("geometry.hole_diameter_mm", g.hole_diameter_mm);
        if peg && hole && g.peg_diameter_mm > g.hole_diameter_mm {
            c.fail(
                "geometry.hole_diameter_mm",
                format!(
                    "must not be below the peg's {} mm (the clearance is the difference), got {}",
                    g.peg_diameter_mm, g.hole_diameter_mm
                ),
            );
        }
        let length = c.positive("geometry.peg_length_mm", g.peg_length_mm);
        if c.positive("geometry.hole_depth_mm", g.hole_depth_mm)
            && g.hole_depth_mm <= INSERTION_DEPTH_MM
        {
            c.fail(
                "geometry.hole_depth_mm",
                format!(
                    "must be deeper than the trials' {INSERTION_DEPTH_MM} mm insertion depth, got {}",
                    g.hole_depth_mm
                ),
            );
        }
        if c.non_negative("geometry.peg_chamfer_mm", g.peg_chamfer_mm) && peg && length {
            let most = (g.peg_diameter_mm / 2.0).min(g.peg_length_mm);
            if g.peg_chamfer_mm >= most {
                c.fail(
                    "geometry.peg_chamfer_mm",
                    format!(
                        "must be below the peg's radius and length ({most} mm), got {}",
                        g.peg_chamfer_mm
                    ),
                );
            }
        }
        if c.non_negative("geometry.hole_chamfer_mm", g.hole_chamfer_mm)
            && g.hole_depth_mm.is_finite()
            && g.hole_chamfer_mm >= g.hole_depth_mm
        {
            c.fail(
                "geometry.hole_chamfer_mm",
                format!("must be below the hole's depth, got {}", g.hole_chamfer_mm),
            );
        }
        let k = &self.contact;
        c.positive("contact.stiffness_n_m", k.stiffness_n_m);
        c.non_negative("contact.hunt_crossley_s_m", k.hunt_crossley_s_m);
        c.non_negative("contact.friction", k.friction);
        c.positive(
            "contact.tangential_stiffness_n_m",
            k.tangential_stiffness_n_m,
        );
        let a = &self.structure;
        for (key, k) in [
            ("structure.lateral_n_m", a.lateral_n_m),
            ("structure.axial_n_m", a.axial_n_m),
            ("structure.tilt_nm_rad", a.tilt_nm_rad),
            ("structure.twist_nm_rad", a.twist_nm_rad),
        ] {
            // `inf` is a rigid arm on that axis.
            if k.is_nan() || k <= 0.0 {
                c.fail(key, format!("must be positive (inf: rigid), got {k}"));
            }
        }
        c.non_negative("structure.damping_ratio", a.damping_ratio);
        c.non_negative("structure.link_mass_kg", a.link_mass_kg);
        let m = &self.mount;
        c.positive("mount.lateral_n_m", m.lateral_n_m);
        c.positive("mount.axial_n_m", m.axial_n_m);
        c.positive("mount.tilt_nm_rad", m.tilt_nm_rad);
        c.positive("mount.twist_nm_rad", m.twist_nm_rad);
        c.non_negative("mount.damping_ratio", m.damping_ratio);
        let s = &self.servo;
        if c.non_negative("servo.latency_ms", s.latency_ms) {
            c.at_most_because(
                "servo.latency_ms",
                s.latency_ms,
                MAX_LATENCY_MS,
                "one second",
            );
        }
        c.positive("servo.bandwidth_hz", s.bandwidth_hz);
        c.positive("dynamics.peg_mass_kg", self.dynamics.peg_mass_kg);
        c.non_negative("dynamics.gravity_m_s2", self.dynamics.gravity_m_s2);
        c.non_negative("sensor.gauge_noise_counts", self.sensor.gauge_noise_counts);
        let dt = self.integration.substep_us;
        if c.finite("integration.substep_us", dt) && !(SUBSTEP_US.0..=SUBSTEP_US.1).contains(&dt) {
            c.fail(
                "integration.substep_us",
                format!(
                    "must be {} to {} µs (the contact springs' explicit integration), got {dt}",
                    SUBSTEP_US.0, SUBSTEP_US.1
                ),
            );
        }
        let d = &self.misalignment;
        for (name, b) in [
            ("a", &d.a),
            ("b", &d.b),
            ("c", &d.c),
            ("d", &d.d),
            ("e", &d.e),
        ] {
            let offset = format!("misalignment.{name}.offset_mm");
            if c.non_negative(&offset, b.offset_mm) && hole {
                c.at_most_because(
                    &offset,
                    b.offset_mm,
                    g.hole_diameter_mm,
                    "the hole's diameter: a start further off misses it",
                );
            }
            let tilt = format!("misalignment.{name}.tilt_deg");
            if c.non_negative(&tilt, b.tilt_deg) {
                c.at_most_because(
                    &tilt,
                    b.tilt_deg,
                    MAX_TILT_DEG,
                    "the peg stays pointed down",
                );
            }
        }
        c
    }

    /// The checked file in SI (mm and µs divided, so a default written in mm gives the
    /// compiled-in metre to the bit).
    fn to_cell(&self) -> VirtualCell {
        let g = &self.geometry;
        let k = &self.contact;
        let m = &self.mount;
        let robot = match (self.robot.profile, self.robot.cycle_ms) {
            (ProfileName::Paper, _) => match &self.arm {
                Some(a) => RobotProfile::Paper(VelocityPi {
                    mass: a.mass_kg,
                    inertia: a.inertia_kg_m2,
                    kp: (a.kp_linear_n_s_m, a.kp_angular_nm_s_rad),
                    ki: (a.ki_linear_n_m, a.ki_angular_nm_rad),
                    period: a.cycle_ms / 1e3,
                }),
                None => RobotProfile::paper(),
            },
            (ProfileName::J519, ms) => RobotProfile::j519(Duration::from_millis(ms.unwrap_or(8))),
        };
        let d = &self.misalignment;
        let bounds = [&d.a, &d.b, &d.c, &d.d, &d.e];
        let conditions = std::array::from_fn(|i| Condition {
            offset_mm: bounds[i].offset_mm,
            tilt_deg: bounds[i].tilt_deg,
            ..CONDITIONS[i]
        });
        VirtualCell {
            physics: CellConfig {
                geometry: Geometry {
                    peg_diameter: g.peg_diameter_mm / 1e3,
                    peg_length: g.peg_length_mm / 1e3,
                    peg_chamfer: g.peg_chamfer_mm / 1e3,
                    hole_diameter: g.hole_diameter_mm / 1e3,
                    hole_chamfer: g.hole_chamfer_mm / 1e3,
                    hole_depth: g.hole_depth_mm / 1e3,
                },
                contact: ContactParams {
                    stiffness: k.stiffness_n_m,
                    hunt_crossley: k.hunt_crossley_s_m,
                    friction: k.friction,
                    tangential_stiffness: k.tangential_stiffness_n_m,
                },
                joint: JointParams {
                    lateral: m.lateral_n_m,
                    axial: m.axial_n_m,
                    tilt: m.tilt_nm_rad,
                    twist: m.twist_nm_rad,
                    damping_ratio: m.damping_ratio,
                },
                structure: ArmStructure {
                    lateral: self.structure.lateral_n_m,
                    axial: self.structure.axial_n_m,
                    tilt: self.structure.tilt_nm_rad,
                    twist: self.structure.twist_nm_rad,
                    damping_ratio: self.structure.damping_ratio,
                    link_mass: self.structure.link_mass_kg,
                },
                servo: ServoParams {
                    latency: self.servo.latency_ms / 1e3,
                    bandwidth_hz: self.servo.bandwidth_hz,
                },
                drive: robot.drive(),
                peg_mass: self.dynamics.peg_mass_kg,
                gravity: self.dynamics.gravity_m_s2,
                substep: self.integration.substep_us / 1e6,
                gauge_noise_counts: self.sensor.gauge_noise_counts,
            },
            robot,
            draw: match d.draw {
                DrawName::PerAxis => MisalignmentDraw::PerAxis,
                DrawName::Radial => MisalignmentDraw::Radial,
            },
            conditions,
        }
    }
}
