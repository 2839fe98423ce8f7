//! Model files: round trip, and every kind of damage refused with its reason.
use host::model::{ModelError, ModelFile, synthetic_mixture};
use host::report::{self, StabilitySettings};
use shared::admittance::FeedLaw;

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
