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
