//! `pegctl model cap`: a model held to the delay check of a cell file's loop, as an
//! engineer with their own demonstrations would run it before `pegctl run`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking

mod common;
use common::pegctl;
use host::controller::config::RunConfig;
use host::model::ModelFile;
use std::path::Path;

/// A folder with the example cell file and a synthetic model that fails its check.
fn setup(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("pegctl-cap-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let example = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/cell.toml");
    std::fs::copy(example, dir.join("cell.toml")).unwrap();
    let model = dir.join("model.json");
    let (code, _, err) = pegctl(&["model", "synth", "--out", model.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    dir
}

/// `pegctl model cap MODEL --config CELL --out OUT`: exit code, stdout, stderr.
fn cap(model: &Path, cell: &Path, out: &Path) -> (i32, String, String) {
    pegctl(&[
        "model",
        "cap",
        model.to_str().unwrap(),
        "--config",
        cell.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

/// The check `pegctl run` makes, on the feed the file runs or, when it fails the feed
/// row, the derived one (what `cap` says to write into `[feed]`).
fn passes_the_runs_check(model: &Path, cell: &Path) -> bool {
    let config = RunConfig::load(cell).unwrap();
    let loop_settings = config.delay().unwrap();
    let (loops, margin) = loop_settings.loops().unwrap();
    let feed =
        host::check::delay_check::derived_feed(&loops, margin, config.checked_feed()).unwrap();
    let gmr = ModelFile::load(model).unwrap().compile(model).unwrap();
    host::check::report::delay(&gmr, &feed, &loop_settings)
        .unwrap()
        .0
        .holds()
}

#[test]
fn a_model_that_fails_the_check_is_capped_until_it_passes_and_a_capped_one_is_kept() {
    let dir = setup("fails");
    let (model, cell) = (dir.join("model.json"), dir.join("cell.toml"));
    assert!(
        !passes_the_runs_check(&model, &cell),
        "the synthetic model fails first"
    );
    let capped = dir.join("capped.json");
    let (code, out, err) = cap(&model, &cell, &capped);
    assert_eq!(code, 0, "{out}{err}");
    // The example's 10 mm/s fails the J519 loop's feed row against the stiff chain:
    // said, with the speed to write.
    assert!(out.contains("FAILS the feed row"), "{out}");
    assert!(out.contains("set [feed] speed_mm_s ="), "{out}");
    assert!(passes_the_runs_check(&capped, &cell), "{out}");
    let file = ModelFile::load(&capped).unwrap();
    assert!(
        file.provenance.contains("held to the delay check"),
        "{}",
        file.provenance
    );
    assert!(file.provenance.starts_with("synthetic"), "the source kept");

    // A model that already passes comes out as it went in.
    let again = dir.join("again.json");
    let (code, out, err) = cap(&capped, &cell, &again);
    assert_eq!(code, 0, "{out}{err}");
    assert!(!out.contains("component "), "nothing cut: {out}");
    let again = ModelFile::load(&again).unwrap();
    let this_cap = again.provenance.rsplit(" | ").next().unwrap_or_default();
    assert!(
        this_cap.contains("no component lowered further"),
        "{}",
        again.provenance
    );
    // (to rounding: the regression is taken anew)
    let again = again.mixture;
    assert_eq!(again.len(), file.mixture.len());
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()) + 1e-30;
    for (k, (a, b)) in again.iter().zip(&file.mixture).enumerate() {
        assert!(close(a.weight, b.weight), "component {k}: weight");
        for j in 0..10 {
            let scale = b.covariance[j][j].sqrt();
            assert!(
                (a.mean[j] - b.mean[j]).abs() <= 1e-9 * scale.max(b.mean[j].abs()),
                "component {k}: mean {j}"
            );
            for i in 0..10 {
                // Relative to the entry's scale: an entry at rounding's size next to
                // its diagonals (1e-20 against 1e-5) is rounding either way.
                let scale = (b.covariance[j][j] * b.covariance[i][i]).sqrt();
                assert!(
                    (a.covariance[j][i] - b.covariance[j][i]).abs() <= 1e-9 * scale,
                    "component {k}: covariance {j},{i}: {} against {}",
                    a.covariance[j][i],
                    b.covariance[j][i]
                );
            }
        }
    }
}

#[test]
fn bad_input_to_cap_is_refused_with_its_reason_and_writes_nothing() {
    let dir = setup("bad");
    let (model, cell) = (dir.join("model.json"), dir.join("cell.toml"));
    let out = dir.join("out.json");
    // No such model.
    let (code, _, err) = cap(&dir.join("none.json"), &cell, &out);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("none.json"), "{err}");
    // A damaged model: its checksum.
    let text = std::fs::read_to_string(&model).unwrap();
    let damaged = dir.join("damaged.json");
    std::fs::write(
        &damaged,
        text.replacen("\"weight\": 0.3", "\"weight\": 0.31", 1),
    )
    .unwrap();
    let (code, _, err) = cap(&damaged, &cell, &out);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("checksum"), "{err}");
    // A cell file with a NaN where a number belongs.
    let bad_cell = dir.join("bad.toml");
    let cell_text = std::fs::read_to_string(&cell).unwrap();
    let broken = cell_text.replacen("speed_mm_s = 10.0", "speed_mm_s = nan", 1);
    assert_ne!(broken, cell_text, "the example has the paper's feed");
    std::fs::write(&bad_cell, broken).unwrap();
    let (code, _, err) = cap(&model, &bad_cell, &out);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("speed_mm_s"), "{err}");
    assert!(!out.exists(), "nothing written");
}
