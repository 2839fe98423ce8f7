//! `pegctl` as a user runs it: exit codes and messages.

mod common;
use common::pegctl;

#[test]
fn synth_writes_a_model_and_report_shows_it_stable() {
    let dir = std::env::temp_dir().join(format!("pegctl-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("model.json");
    let (code, _, err) = pegctl(&["model", "synth", "--out", model.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    // Theorem 1 holds; the delay check (default: Stream Motion at 8 ms against the
    // stiff chain) refuses its ~2 mm/s/N dampers: exit 3. Without it: exit 0.
    let (code, out, err) = pegctl(&["model", "report", model.to_str().unwrap()]);
    assert_eq!(code, 3, "{out}{err}");
    assert!(out.contains("verdict: STABLE"), "{out}");
    assert!(out.contains("15/15 components"), "{out}");
    assert!(
        out.contains(
            "Delay check (sampled loop against a stiff contact, gain margin 2.00): UNSTABLE"
        ),
        "{out}"
    );
    let (code, out, err) = pegctl(&["model", "report", model.to_str().unwrap(), "--loop", "none"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(!out.contains("Delay check"), "{out}");
    assert!(dir.join("model.json").exists());

    // A damaged model: exit 2 and the reason, no report.
    let path = dir.join("model.json");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(
        &path,
        text.replacen("\"weight\": 0.3", "\"weight\": 0.31", 1),
    )
    .unwrap();
    let (code, _, err) = pegctl(&["model", "report", path.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(err.contains("checksum"), "{err}");

    // Theorem 1 fails with a negative feed admittance (a feed that speeds up under load): exit 3.
    pegctl(&["model", "synth", "--out", path.to_str().unwrap()]);
    let (code, out, _) = pegctl(&[
        "model",
        "report",
        path.to_str().unwrap(),
        "--stop-force=-20",
    ]);
    assert_eq!(code, 3, "{out}");
    assert!(out.contains("NOT SHOWN STABLE"));
}

/// `pegctl identify` on a file without `[identify]` says so and exits 2 before it opens
/// the sensor or reaches for the robot (the example's `can0` is not on this machine);
/// with the table, the missing interface is the error, named.
#[test]
fn identify_needs_its_table_and_names_what_is_missing() {
    let dir = std::env::temp_dir().join(format!("pegctl-cli-identify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let example = include_str!("../examples/cell.toml");
    let plain = dir.join("cell.toml");
    std::fs::write(&plain, example).unwrap();
    let (code, _, err) = pegctl(&["identify", "--config", plain.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("no [identify] table"), "{err}");
    let table: String = example
        .lines()
        .skip_while(|l| !l.starts_with("# [identify]"))
        .take_while(|l| !l.starts_with("# [delay]"))
        .map(|l| l.strip_prefix("# ").unwrap_or(l).to_string() + "\n")
        .collect();
    let with = dir.join("with.toml");
    std::fs::write(
        &with,
        example.replace("interface = \"can0\"", "interface = \"no-such-can\"") + &table,
    )
    .unwrap();
    let (code, _, err) = pegctl(&["identify", "--config", with.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("no-such-can"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Output into a closed pipe (`pegctl model report m.json | head`) ends a report
/// quietly, by SIGPIPE as for any Unix tool, never by a panic.
#[test]
fn a_report_into_a_closed_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    use std::process::{Command, Stdio};
    let dir = std::env::temp_dir().join(format!("pegctl-pipe-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("model.json");
    let (code, _, err) = pegctl(&["model", "synth", "--out", model.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let mut child = Command::new(env!("CARGO_BIN_EXE_pegctl"))
        .args(["model", "report", model.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader is gone before the report is written
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(
        out.status.signal(),
        Some(libc::SIGPIPE),
        "{:?}: {err}",
        out.status
    );
}
