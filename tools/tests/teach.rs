//! `teach` as a user runs it: simulated demonstrations to a stable model file.
use std::process::Command;

#[test]
fn teach_writes_a_stable_model_and_reports_the_held_out_error() {
    let dir = std::env::temp_dir().join(format!("teach-test-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_teach"))
        .args([
            "--demos",
            "8",
            "--held-out",
            "2",
            "--components",
            "3",
            "--out",
        ])
        .arg(&dir)
        .output()
        .expect("teach runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("verdict: STABLE"), "{text}");
    assert!(text.contains("held-out prediction error"), "{text}");
    // The model it wrote loads, verifies and compiles.
    let model = host::model::ModelFile::load(&dir.join("model.json")).expect("a valid model file");
    assert_eq!(
        model
            .compile(&dir.join("model.json"))
            .expect("compiles")
            .len(),
        3
    );
}
