//! Model files: a fitted Gaussian mixture over (wrench, corrective velocity), with a
//! format version and a checksum, written atomically.
//!
//! The file is JSON so a person can read it; the checksum is CRC-32C over the
//! postcard encoding of the mixture (canonical bytes, independent of JSON
//! formatting), so an edited, truncated or half-written file never loads.

use std::path::Path;

use crc::{CRC_32_ISCSI, Crc};
use nalgebra::{Matrix4, Matrix6, SMatrix, Vector6};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use shared::gmr::{CellGmr, CompileError, JointGaussian};

/// The `format` field of every model file.
pub const FORMAT: &str = "pegctl-gmm";
/// The version this build writes and reads.
pub const VERSION: u32 = 1;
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
    /// The joint mixture over `[F_x F_y F_z M_x M_y M_z v_x v_y ω_x ω_y]`.
    pub mixture: Vec<JointGaussian>,
    /// CRC-32C of the postcard encoding of `mixture`, as 8 hex digits.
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
    /// The mixture does not compile into an evaluator.
    #[error("{path}: invalid mixture: {reason:?}")]
    Mixture {
        /// The file.
        path: String,
        /// Why.
        reason: CompileError,
    },
}

fn checksum(mixture: &[JointGaussian]) -> String {
    // Vec<JointGaussian> always serialises: postcard fails only on a full buffer.
    let bytes = postcard::to_allocvec(mixture).unwrap_or_default();
    format!("{:08x}", CRC32C.checksum(&bytes))
}

impl ModelFile {
    /// Wraps a mixture with its format, version and checksum.
    pub fn new(provenance: impl Into<String>, mixture: Vec<JointGaussian>) -> Self {
        Self {
            format: FORMAT.into(),
            version: VERSION,
            provenance: provenance.into(),
            checksum: checksum(&mixture),
            mixture,
        }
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
        let expected = checksum(&file.mixture);
        if expected != file.checksum {
            return Err(ModelError::Checksum {
                path: name,
                found: file.checksum,
                expected,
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
