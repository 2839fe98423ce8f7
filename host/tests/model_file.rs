//! Model files: round trip, and every kind of damage refused with its reason.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking
mod common;

use host::check::report::{self, StabilitySettings};
use host::model::{ModelError, ModelFile, synthetic_mixture};
use shared::admittance::FeedLaw;
use shared::gmr::JointGaussian;

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("pegctl-test-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn round_trip_is_exact_and_atomic() {
    let dir = temp_dir("roundtrip");
    let path = dir.join("model.json");
    let file = ModelFile::new("test", synthetic_mixture(3));
    file.save(&path).unwrap();
    let back = ModelFile::load(&path).unwrap();
    assert_eq!(back, file, "every f64 survives JSON exactly");
    assert!(
        !dir.join("model.json.tmp").exists(),
        "no temporary left behind"
    );
    let gmr = back.compile(&path).unwrap();
    assert_eq!(gmr.len(), 15);
}

#[test]
fn damaged_files_are_refused_with_the_reason() {
    let dir = temp_dir("damage");
    let path = dir.join("model.json");
    ModelFile::new("test", synthetic_mixture(4))
        .save(&path)
        .unwrap();
    let text = std::fs::read_to_string(&path).unwrap();

    // Truncated (a crash mid-write without the atomic rename).
    std::fs::write(&path, &text[..text.len() / 2]).unwrap();
    assert!(matches!(
        ModelFile::load(&path),
        Err(ModelError::Parse { .. })
    ));

    // One digit of one covariance changed.
    let mut file: ModelFile = serde_json::from_str(&text).unwrap();
    file.mixture[3].covariance[1][1] *= 1.0000001;
    std::fs::write(&path, serde_json::to_string(&file).unwrap()).unwrap();
    assert!(matches!(
        ModelFile::load(&path),
        Err(ModelError::Checksum { .. })
    ));

    // Another version.
    let mut file: ModelFile = serde_json::from_str(&text).unwrap();
    file.version = 99;
    std::fs::write(&path, serde_json::to_string(&file).unwrap()).unwrap();
    assert!(matches!(
        ModelFile::load(&path),
        Err(ModelError::Version { version: 99, .. })
    ));

    // A consistent file whose mixture is not a valid model (checksum recomputed).
    let mut mixture = synthetic_mixture(4);
    mixture[0].weight = 5.0;
    ModelFile::new("bad", mixture).save(&path).unwrap();
    let loaded = ModelFile::load(&path).unwrap();
    assert!(matches!(
        loaded.compile(&path),
        Err(ModelError::Mixture { .. })
    ));

    // Missing file.
    assert!(matches!(
        ModelFile::load(&dir.join("nope.json")),
        Err(ModelError::Io { .. })
    ));
}

#[test]
fn the_synthetic_model_is_stable_and_yields() {
    let gmr = ModelFile::new("t", synthetic_mixture(1))
        .compile(std::path::Path::new("t"))
        .unwrap();
    let (r, text) = report::stability(&gmr, &FeedLaw::default(), &StabilitySettings::default());
    assert!(r.holds(), "{text}");
    assert!(
        r.worst_component().1 > 0.0,
        "strictly yielding on the driven axes"
    );
    // Reversing every damper makes it push into contact, and the report says so.
    let mut mixture = synthetic_mixture(1);
    for g in mixture.iter_mut() {
        for r in 6..10 {
            for c in 0..6 {
                g.covariance[r][c] = -g.covariance[r][c];
                g.covariance[c][r] = -g.covariance[c][r];
            }
            g.mean[r] = -g.mean[r];
        }
    }
    let gmr = ModelFile::new("t", mixture)
        .compile(std::path::Path::new("t"))
        .unwrap();
    let (r, text) = report::stability(&gmr, &FeedLaw::default(), &StabilitySettings::default());
    assert!(!r.holds());
    assert!(text.contains("NOT SHOWN STABLE"));
}

#[test]
fn channels_and_units_are_checked() {
    let dir = temp_dir("channels");
    let path = dir.join("model.json");
    let honest = ModelFile::new("test", synthetic_mixture(5));
    assert_eq!(honest.channels, host::model::CHANNELS);
    assert_eq!(honest.units[3], "N·m");
    // A consistent file in another channel order is refused, not reinterpreted.
    let mut foreign = honest.clone();
    foreign.channels.swap(0, 1);
    foreign.seal().save(&path).unwrap();
    assert!(matches!(
        ModelFile::load(&path),
        Err(ModelError::Channels { .. })
    ));
    // Another unit system likewise.
    let mut foreign = honest.clone();
    foreign.units[0] = "lbf".into();
    foreign.seal().save(&path).unwrap();
    assert!(matches!(
        ModelFile::load(&path),
        Err(ModelError::Channels { .. })
    ));
    // And a swap without resealing is caught by the checksum.
    let mut edited = honest;
    edited.channels.swap(0, 1);
    edited.save(&path).unwrap();
    assert!(matches!(
        ModelFile::load(&path),
        Err(ModelError::Checksum { .. })
    ));
}

#[test]
fn the_compiled_file_loads_the_same_evaluator_and_refuses_damage() {
    use host::model::CompiledModel;
    use shared::frames::{Tip, Wrench};
    let dir = temp_dir("compiled");
    let (json, gmr_path) = (dir.join("model.json"), dir.join("model.gmr"));
    let file = ModelFile::new("test", synthetic_mixture(6));
    file.save(&json).unwrap();
    let gmr = file.compile(&json).unwrap();
    CompiledModel::save(&gmr, &gmr_path).unwrap();
    let back = CompiledModel::load(&gmr_path).unwrap();
    assert_eq!(back, gmr);
    let w = Wrench::<Tip>::from_array([1.0, -2.0, 5.0, 0.01, 0.02, 0.0]);
    assert_eq!(back.evaluate(&w), gmr.evaluate(&w));
    // Every single flipped byte is refused with a reason.
    let bytes = std::fs::read(&gmr_path).unwrap();
    for i in (0..bytes.len()).step_by(7) {
        let mut bad = bytes.clone();
        bad[i] ^= 0x40;
        std::fs::write(&gmr_path, &bad).unwrap();
        assert!(
            matches!(
                CompiledModel::load(&gmr_path),
                Err(ModelError::Compiled { .. })
            ),
            "byte {i}"
        );
    }
    // A JSON model is not a compiled one.
    assert!(matches!(
        CompiledModel::load(&json),
        Err(ModelError::Compiled { .. })
    ));
}

/// A model stored as a Python fit in mm/s, deg/s and N·mm would store it: SI value =
/// stored × scale, so the stored numbers are the SI ones divided by the scales.
const PYTHON_SCALING: [f64; 10] = [
    1.0,
    1.0,
    1.0,
    1e-3, // N·mm
    1e-3,
    1e-3,
    1e-3, // mm/s
    1e-3,
    std::f64::consts::PI / 180.0, // deg/s
    std::f64::consts::PI / 180.0,
];

fn stored_in(mixture: &[JointGaussian], scaling: &[f64; 10]) -> Vec<JointGaussian> {
    mixture
        .iter()
        .map(|g| JointGaussian {
            weight: g.weight,
            mean: std::array::from_fn(|i| g.mean[i] / scaling[i]),
            covariance: std::array::from_fn(|i| {
                std::array::from_fn(|j| g.covariance[i][j] / (scaling[i] * scaling[j]))
            }),
        })
        .collect()
}

fn imported(scaling: Vec<f64>, mixture: Vec<JointGaussian>) -> ModelFile {
    let mut file = ModelFile::new("fitted in Python (mm/s, deg/s, N·mm)", mixture);
    file.scaling = Some(scaling);
    file.seal()
}

#[test]
fn a_model_stored_in_mm_per_s_and_n_mm_predicts_as_the_si_model() {
    use host::learn::regression::Regression64;
    use shared::frames::{Tip, Wrench};
    use shared::gmr::CellGmr;
    let dir = temp_dir("scaling");
    let path = dir.join("model.json");
    let si = synthetic_mixture(2);
    let stored = stored_in(&si, &PYTHON_SCALING);
    imported(PYTHON_SCALING.to_vec(), stored.clone())
        .save(&path)
        .unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("\"scaling\"") && text.contains("\"version\": 3"));
    let loaded = ModelFile::load(&path).unwrap();
    assert_eq!(loaded.scaling, Some(vec![1.0; 10]), "loaded in SI");
    for (a, b) in loaded.mixture.iter().zip(&si) {
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-13 * y.abs().max(1e-300);
        assert!(a.mean.iter().zip(&b.mean).all(|(x, y)| close(*x, *y)));
        for (ra, rb) in a.covariance.iter().zip(&b.covariance) {
            assert!(ra.iter().zip(rb).all(|(x, y)| close(*x, *y)));
        }
    }
    // The reference: the SI model evaluated directly, in f32 (the cell's evaluator)
    // and in f64.
    let (ours, reference) = (
        loaded.compile(&path).unwrap(),
        CellGmr::compile(&si).unwrap(),
    );
    let (ours64, reference64) = (
        Regression64::new(&loaded.mixture).unwrap(),
        Regression64::new(&si).unwrap(),
    );
    let unscaled = CellGmr::compile(&stored).unwrap();
    let mut unscaled_differs = false;
    for k in 0..60u32 {
        let a = f64::from(k) * 0.7;
        let w = [
            3.0 * a.cos(),
            3.0 * a.sin(),
            2.0 + f64::from(k % 7) * 2.0,
            0.05 * (1.3 * a).sin(),
            0.05 * (0.7 * a).cos(),
            0.002 * a.sin(),
        ];
        let wrench = Wrench::<Tip>::from_array(w.map(|x| x as f32));
        let (v, v_ref32) = (
            ours.evaluate(&wrench).unwrap(),
            reference.evaluate(&wrench).unwrap(),
        );
        for (x, y) in v.iter().zip(&v_ref32) {
            assert!(
                (x - y).abs() <= 1e-5 * y.abs() + 1e-9,
                "probe {k}: {v:?} vs {v_ref32:?}"
            );
        }
        let (v, v_ref) = (
            ours64.predict(&w, k as usize).unwrap(),
            reference64.predict(&w, k as usize).unwrap(),
        );
        for (x, y) in v.iter().zip(&v_ref) {
            assert!(
                (x - y).abs() <= 1e-12 * y.abs() + 1e-15,
                "probe {k}: {v:?} vs {v_ref:?}"
            );
        }
        let raw = unscaled.evaluate(&wrench).unwrap_or_default();
        unscaled_differs |= raw
            .iter()
            .zip(&v_ref32)
            .any(|(x, y)| (x - y).abs() > 1e-3 * y.abs() + 1e-6);
    }
    assert!(
        unscaled_differs,
        "the scaling matters: unscaled, the stored mixture predicts otherwise"
    );
}

#[test]
fn version_2_files_load_and_bad_scalings_are_refused_with_the_reason() {
    use crc::{CRC_32_ISCSI, Crc};
    let dir = temp_dir("scaling-refused");
    let path = dir.join("model.json");
    let si = synthetic_mixture(3);

    // A version 2 file (no scaling; its checksum over channels, units and mixture,
    // computed here as version 2 did) loads, as SI.
    let mut old = ModelFile::new("version 2", si.clone());
    old.version = 2;
    old.scaling = None;
    let bytes = postcard::to_allocvec(&(&old.channels, &old.units, &old.mixture)).unwrap();
    old.checksum = format!("{:08x}", Crc::<u32>::new(&CRC_32_ISCSI).checksum(&bytes));
    let text = serde_json::to_string_pretty(&old).unwrap();
    assert!(!text.contains("scaling"));
    std::fs::write(&path, text).unwrap();
    let loaded = ModelFile::load(&path).unwrap();
    assert_eq!(loaded, ModelFile::new("version 2", si.clone()));
    // What the file stores is what is reported, not the loaded model's re-sealed sum.
    let (_, stored, version) = ModelFile::load_verified(&path).unwrap();
    assert_eq!((stored.as_str(), version), (old.checksum.as_str(), 2));
    assert_ne!(stored, loaded.checksum);
    let path_text = path.to_str().unwrap();
    let (_, out, _) = common::pegctl(&["model", "report", path_text]);
    assert!(
        out.contains(&format!(
            "(format version 2): K = 15 components, checksum {stored} verified"
        )),
        "{out}"
    );

    let refused = |file: ModelFile| {
        file.save(&path).unwrap();
        match ModelFile::load(&path) {
            Err(ModelError::Scaling { reason, .. }) => reason,
            other => panic!("not refused for its scaling: {other:?}"),
        }
    };
    let with = |i: usize, s: f64| {
        let mut scaling = PYTHON_SCALING.to_vec();
        scaling[i] = s;
        imported(scaling, stored_in(&si, &PYTHON_SCALING))
    };
    assert!(refused(with(6, 0.0)).contains("channel vx: factor 0"));
    assert!(refused(with(3, -1e-3)).contains("channel Mx: factor -0.001"));
    assert!(refused(imported(vec![1.0; 9], si.clone())).contains("9 factors for 10 channels"));
    let mut v2_with_scaling = imported(vec![1.0; 10], si.clone());
    v2_with_scaling.version = 2;
    assert!(refused(v2_with_scaling).contains("version 2"));
    let mut v3_without = ModelFile::new("t", si.clone());
    v3_without.scaling = None;
    assert!(refused(v3_without.seal()).contains("version 3"));

    // JSON has no NaN or infinity: serde_json writes NaN as null, and neither that
    // nor a factor too large for f64 parses.
    with(9, f64::NAN).save(&path).unwrap();
    assert!(matches!(
        ModelFile::load(&path),
        Err(ModelError::Parse { .. })
    ));
    let text = serde_json::to_string_pretty(&imported(PYTHON_SCALING.to_vec(), si.clone()))
        .unwrap()
        .replacen("0.001", "1e999", 1);
    std::fs::write(&path, text).unwrap();
    assert!(matches!(
        ModelFile::load(&path),
        Err(ModelError::Parse { .. })
    ));
    // A scale edited without resealing: the checksum covers the scaling.
    let mut edited = imported(PYTHON_SCALING.to_vec(), stored_in(&si, &PYTHON_SCALING));
    if let Some(s) = edited.scaling.as_mut() {
        s[6] = 1.0;
    }
    edited.save(&path).unwrap();
    assert!(matches!(
        ModelFile::load(&path),
        Err(ModelError::Checksum { .. })
    ));
}
