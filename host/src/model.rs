//! Model files: a fitted Gaussian mixture over (wrench, corrective velocity), with a
//! format version and a checksum, written atomically.
//!
//! The file is JSON so a person can read it (and a model fitted elsewhere can be
//! brought in): channel names and units, then the mixture in SI units; the checksum
//! is CRC-32C over the postcard encoding of channels, units and mixture (canonical
//! bytes, independent of JSON formatting), so an edited, truncated or half-written
//! file never loads.
//!
//! The compiled form (`.gmr`, [`CompiledModel`]) is what the evaluator loads without
//! any linear algebra: a magic, a version, the postcard encoding of the compiled
//! evaluator and its CRC-32C.

use std::path::Path;

use crc::{CRC_32_ISCSI, Crc};
use nalgebra::{Matrix4, Matrix6, SMatrix, Vector6};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use shared::gmr::{CellGmr, CompileError, JointGaussian};

/// The `format` field of every model file.
pub const FORMAT: &str = "pegctl-gmm";
/// The version this build writes and reads (2: channel names and units).
pub const VERSION: u32 = 2;
/// The joint channels, in the mixture's order.
pub const CHANNELS: [&str; 10] = ["Fx", "Fy", "Fz", "Mx", "My", "Mz", "vx", "vy", "wx", "wy"];
/// Their units.
pub const UNITS: [&str; 10] = [
    "N", "N", "N", "N·m", "N·m", "N·m", "m/s", "m/s", "rad/s", "rad/s",
];
const CRC32C: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

/// A model as stored on disk.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelFile {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`] for files this build writes.
    pub version: u32,
    /// Where the model came from (demonstrations, fit settings, or "synthetic").
    pub provenance: String,
    /// The joint channels, in order: always [`CHANNELS`] (a file in another order is
    /// refused, not reinterpreted).
    pub channels: Vec<String>,
    /// Their units: always [`UNITS`] (the mixture is in SI).
    pub units: Vec<String>,
    /// The joint mixture over `[F_x F_y F_z M_x M_y M_z v_x v_y ω_x ω_y]`.
    pub mixture: Vec<JointGaussian>,
    /// CRC-32C of the postcard encoding of channels, units and mixture, 8 hex digits.
    pub checksum: String,
}

/// Why a model file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Not JSON of the expected shape (truncated, edited, another kind of file).
    #[error("{path}: not a model file: {source}")]
    Parse {
        /// The file.
        path: String,
        /// The cause.
        source: serde_json::Error,
    },
    /// Another format or version.
    #[error(
        "{path}: format {format:?} version {version}, this build reads {FORMAT:?} version {VERSION}"
    )]
    Version {
        /// The file.
        path: String,
        /// Its format field.
        format: String,
        /// Its version field.
        version: u32,
    },
    /// The checksum does not match the mixture.
    #[error(
        "{path}: checksum {found} does not match the content ({expected}): the file was altered or damaged"
    )]
    Checksum {
        /// The file.
        path: String,
        /// The stored checksum.
        found: String,
        /// The checksum of what is there.
        expected: String,
    },
    /// Channels or units other than this build's (a model from another tool with
    /// another order or unit system).
    #[error(
        "{path}: channels {channels:?} in {units:?}; this build reads {CHANNELS:?} in {UNITS:?}"
    )]
    Channels {
        /// The file.
        path: String,
        /// Its channel names.
        channels: Vec<String>,
        /// Its units.
        units: Vec<String>,
    },
    /// A compiled model file that is not one, or of another version.
    #[error("{path}: not a compiled model of this version ({reason})")]
    Compiled {
        /// The file.
        path: String,
        /// Why.
        reason: &'static str,
    },
    /// The mixture does not compile into an evaluator.
    #[error("{path}: invalid mixture: {reason:?}")]
    Mixture {
        /// The file.
        path: String,
        /// Why.
        reason: CompileError,
    },
}

fn checksum(channels: &[String], units: &[String], mixture: &[JointGaussian]) -> String {
    // These always serialise: postcard fails only on a full buffer.
    let bytes = postcard::to_allocvec(&(channels, units, mixture)).unwrap_or_default();
    format!("{:08x}", CRC32C.checksum(&bytes))
}

impl ModelFile {
    /// Wraps a mixture with its format, version and checksum.
    pub fn new(provenance: impl Into<String>, mixture: Vec<JointGaussian>) -> Self {
        let channels: Vec<String> = CHANNELS.iter().map(|c| c.to_string()).collect();
        let units: Vec<String> = UNITS.iter().map(|u| u.to_string()).collect();
        Self {
            format: FORMAT.into(),
            version: VERSION,
            provenance: provenance.into(),
            checksum: checksum(&channels, &units, &mixture),
            channels,
            units,
            mixture,
        }
    }

    /// Recomputes the checksum over what the file now holds: for a tool that fills the
    /// fields itself (an import from another fitter); `load` still checks channels,
    /// units and the mixture.
    pub fn seal(mut self) -> Self {
        self.checksum = checksum(&self.channels, &self.units, &self.mixture);
        self
    }

    /// Reads and verifies a model file.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            path: name.clone(),
            source,
        })?;
        let file: ModelFile = serde_json::from_str(&text).map_err(|source| ModelError::Parse {
            path: name.clone(),
            source,
        })?;
        if file.format != FORMAT || file.version != VERSION {
            return Err(ModelError::Version {
                path: name,
                format: file.format,
                version: file.version,
            });
        }
        let expected = checksum(&file.channels, &file.units, &file.mixture);
        if expected != file.checksum {
            return Err(ModelError::Checksum {
                path: name,
                found: file.checksum,
                expected,
            });
        }
        if file.channels != CHANNELS || file.units != UNITS {
            return Err(ModelError::Channels {
                path: name,
                channels: file.channels,
                units: file.units,
            });
        }
        Ok(file)
    }

    /// Writes the file atomically: a temporary file in the same folder, synced, then
    /// renamed over the target, so a crash leaves the old file or the new one.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let io = |source| ModelError::Io {
            path: path.display().to_string(),
            source,
        };
        let text = serde_json::to_string_pretty(self).map_err(|e| io(std::io::Error::other(e)))?;
        let tmp = path.with_extension("json.tmp");
        {
            use std::io::Write;
            let mut f = std::fs::File::create(&tmp).map_err(io)?;
            f.write_all(text.as_bytes()).map_err(io)?;
            f.sync_all().map_err(io)?;
        }
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// The evaluator the board and the controller run.
    pub fn compile(&self, path: &Path) -> Result<CellGmr, ModelError> {
        CellGmr::compile(&self.mixture).map_err(|reason| ModelError::Mixture {
            path: path.display().to_string(),
            reason,
        })
    }
}

/// The compiled model file: what the evaluator loads directly.
pub struct CompiledModel;

impl CompiledModel {
    /// The first bytes of every compiled model file.
    pub const MAGIC: &'static [u8; 8] = b"PEGGMR\0\x01";

    /// `MAGIC ‖ postcard(evaluator) ‖ CRC-32C(MAGIC ‖ postcard) LE`, written atomically.
    pub fn save(gmr: &CellGmr, path: &Path) -> Result<(), ModelError> {
        let io = |source| ModelError::Io {
            path: path.display().to_string(),
            source,
        };
        let mut bytes = Self::MAGIC.to_vec();
        bytes.extend(postcard::to_allocvec(gmr).map_err(|e| io(std::io::Error::other(e)))?);
        let crc = CRC32C.checksum(&bytes);
        bytes.extend(crc.to_le_bytes());
        let tmp = path.with_extension("gmr.tmp");
        std::fs::write(&tmp, &bytes).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Reads and verifies a compiled model file.
    pub fn load(path: &Path) -> Result<CellGmr, ModelError> {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
            path: name.clone(),
            source,
        })?;
        let compiled = |reason| ModelError::Compiled {
            path: name.clone(),
            reason,
        };
        if bytes.len() < Self::MAGIC.len() + 4 || &bytes[..Self::MAGIC.len()] != Self::MAGIC {
            return Err(compiled("no PEGGMR magic of version 1"));
        }
        let (body, crc) = bytes.split_at(bytes.len() - 4);
        if CRC32C.checksum(body) != u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]) {
            return Err(compiled("checksum mismatch: altered or damaged"));
        }
        postcard::from_bytes(&body[Self::MAGIC.len()..])
            .map_err(|_| compiled("the evaluator does not decode"))
    }
}

/// A synthetic state-varying admittance of the kind demonstrations produce, for
/// exercising the chain before any are recorded: 15 linear dampers, one per contact
/// regime (free space, lateral contact in 8 directions, tilt about ±x and ±y, and
/// axial contact at two depths), each yielding (`A^i ⪰ 0` on the contact axes, with a
/// symmetric force–tilt coupling) and with zero preload (`μ_ẋ = A μ_w`), gains
/// varied ±20 % by `seed`. It is labelled "synthetic" in its provenance.
pub fn synthetic_mixture(seed: u64) -> Vec<JointGaussian> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut regimes: Vec<([f64; 6], f64)> = vec![([0.0; 6], 0.3)];
    for k in 0..8 {
        let a = f64::from(k) * std::f64::consts::FRAC_PI_4;
        regimes.push(([3.0 * a.cos(), 3.0 * a.sin(), 4.0, 0.0, 0.0, 0.0], 0.05));
    }
    for (mx, my) in [(0.05, 0.0), (-0.05, 0.0), (0.0, 0.05), (0.0, -0.05)] {
        regimes.push(([0.0, 0.0, 6.0, mx, my, 0.0], 0.05));
    }
    for fz in [8.0, 15.0] {
        regimes.push(([0.0, 0.0, fz, 0.0, 0.0, 0.0], 0.05));
    }
    let wrench_cov = Matrix6::from_diagonal(&Vector6::new(1.0, 1.0, 9.0, 4e-4, 4e-4, 1e-4));
    let residual = Matrix4::from_diagonal(&nalgebra::Vector4::new(1e-7, 1e-7, 1e-5, 1e-5));
    regimes
        .into_iter()
        .map(|(mean_w, weight)| {
            let jitter = |rng: &mut StdRng| -> f64 { rng.random_range(0.8..1.2) };
            let c_force = 2e-3 * jitter(&mut rng); // m/s per N: 2 mm/s per N
            let c_moment = 0.5 * jitter(&mut rng); // rad/s per N·m
            let coupling = 0.3 * (c_force * c_moment).sqrt();
            let mut a = SMatrix::<f64, 4, 6>::zeros();
            a[(0, 0)] = c_force; // F_x → v_x
            a[(1, 1)] = c_force; // F_y → v_y
            a[(2, 3)] = c_moment; // M_x → ω_x
            a[(3, 4)] = c_moment; // M_y → ω_y
            a[(0, 4)] = coupling; // M_y → v_x  (symmetric with F_x → ω_y)
            a[(3, 0)] = coupling;
            a[(1, 3)] = -coupling; // M_x → v_y (symmetric with F_y → ω_x)
            a[(2, 1)] = -coupling;
            let mean_v = a * Vector6::from(mean_w);
            JointGaussian::from_admittance(
                weight,
                mean_w,
                &wrench_cov,
                &a,
                [mean_v[0], mean_v[1], mean_v[2], mean_v[3]],
                &residual,
            )
        })
        .collect()
}
