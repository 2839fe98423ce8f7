//! Writes what `pegctl identify` measured into a cell file's `[delay]` table, keeping
//! every other line and comment as it was (`toml_edit`): the transport delay, the
//! servo's bandwidth and the axial stiffness range. A file without `[delay]` (the J519
//! preset) gets the whole table, the preset's values with the measured ones in place.
//! The new text must load as a cell file before it replaces the old one (atomically).

use std::path::Path;

use toml_edit::{Array, DocumentMut, Item, Table, Value};

use super::Identified;
use crate::check::loop_settings::LoopSettings;
use crate::controller::config::RunConfig;

/// Why the file was not updated (it is unchanged).
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file is not TOML.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message.
        message: String,
    },
    /// The `[delay]` table models a velocity-PI arm, which has no position servo to
    /// measure.
    #[error(
        "{path}: [delay] has [delay.arm] (a torque-level velocity PI); identify measures a position servo's delay (Stream Motion)"
    )]
    ArmProfile {
        /// The file.
        path: String,
    },
    /// The updated text does not load (it was not written).
    #[error("{path}: the updated file would not load: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// Why.
        message: String,
    },
}

/// A number rounded to what the measurement resolves (4 significant figures), so the
/// file reads as written by a person.
fn rounded(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let scale = 10f64.powi(3 - x.abs().log10().floor() as i32);
    (x * scale).round() / scale
}

fn pair(a: f64, b: f64) -> Value {
    let mut array = Array::new();
    array.push(rounded(a));
    array.push(rounded(b));
    Value::Array(array)
}

/// Sets `key` of `table` to `v` with the comment `note`, keeping the old value's
/// comment after it (unless it was identify's own).
fn set(table: &mut Table, key: &str, mut v: Value, note: &str) {
    let old = table
        .get(key)
        .and_then(Item::as_value)
        .and_then(|old| old.decor().suffix())
        .and_then(|s| s.as_str())
        .map(|s| s.trim().trim_start_matches('#').trim().to_string())
        .unwrap_or_default();
    let comment = if old.is_empty() || old.starts_with("pegctl identify") {
        format!("   # {note}")
    } else {
        format!("   # {note} (was: {old})")
    };
    v.decor_mut().set_suffix(comment);
    table.insert(key, Item::Value(v));
}

/// `text` (a cell file) with `measured` in its `[delay]` table; `current` is the loop
/// the file models now (its `[delay]`, or the preset it falls back on). `path` labels
/// errors.
pub fn with_identified(
    text: &str,
    current: &LoopSettings,
    measured: &Identified,
    path: &str,
) -> Result<String, WriteError> {
    let mut doc: DocumentMut =
        text.parse()
            .map_err(|e: toml_edit::TomlError| WriteError::Parse {
                path: path.to_string(),
                message: e.to_string().trim_end().to_string(),
            })?;
    if current.arm.is_some() {
        return Err(WriteError::ArmProfile {
            path: path.to_string(),
        });
    }
    let fresh = !doc.contains_table("delay");
    let table = doc
        .entry("delay")
        .or_insert(Item::Table(Table::new()))
        .as_table_mut()
        .ok_or_else(|| WriteError::Parse {
            path: path.to_string(),
            message: "`delay` is not a table".into(),
        })?;
    if fresh {
        let preset = "the preset's (written by pegctl identify)";
        table.decor_mut().set_prefix(
            "\n# The loop the delay-aware check models: the J519 preset at robot.cycle_ms, with\n# what pegctl identify measured.\n",
        );
        set(table, "cycle_ms", current.cycle_ms.into(), preset);
        // Its place in the table's order; the measured value follows.
        table.insert("transport_delay_ms", Item::Value(0.0.into()));
        set(
            table,
            "linear_shaping_lag_ms",
            current.linear_shaping_lag_ms.into(),
            preset,
        );
        set(
            table,
            "tilt_shaping_lag_ms",
            current.tilt_shaping_lag_ms.into(),
            preset,
        );
        let [lo, hi] = current.lateral_stiffness_n_per_m;
        set(table, "lateral_stiffness_n_per_m", pair(lo, hi), preset);
        let [lo, hi] = current.tilt_stiffness_nm_per_rad;
        set(table, "tilt_stiffness_nm_per_rad", pair(lo, hi), preset);
        set(table, "gain_margin", current.gain_margin.into(), preset);
    }
    let d = &measured.delay;
    let s = &measured.stiffness;
    set(
        table,
        "transport_delay_ms",
        rounded(measured.transport_delay() * 1e3).into(),
        &format!(
            "pegctl identify: setpoint to force {:.1} ms less one {:.0} ms cycle",
            d.command_delay * 1e3,
            measured.cycle * 1e3
        ),
    );
    set(
        table,
        "servo_bandwidth_hz",
        rounded(d.bandwidth_hz).into(),
        &format!("pegctl identify: the step's fit, rms {:.3} N", d.rms),
    );
    set(
        table,
        "axial_stiffness_n_per_m",
        pair(s.range[0], s.range[1]),
        &format!(
            "pegctl identify: press halves; whole press {:.4e} N/m over {} points",
            s.stiffness, s.points
        ),
    );
    Ok(doc.to_string())
}

/// Writes `measured` into the cell file at `path` (whose loaded form is `config`),
/// after checking the new text loads; returns the new text.
pub fn write_identified(
    path: &Path,
    config: &RunConfig,
    measured: &Identified,
) -> Result<String, WriteError> {
    let name = path.display().to_string();
    let io = |source| WriteError::Io {
        path: name.clone(),
        source,
    };
    let text = std::fs::read_to_string(path).map_err(io)?;
    let current = config.delay().map_err(|e| WriteError::Invalid {
        path: name.clone(),
        message: e.to_string(),
    })?;
    let updated = with_identified(&text, &current, measured, &name)?;
    let base = path.parent().unwrap_or(Path::new(""));
    RunConfig::parse(&updated, base, &name).map_err(|e| WriteError::Invalid {
        path: name.clone(),
        message: e.to_string(),
    })?;
    let temporary = path.with_extension("toml.identify-tmp");
    std::fs::write(&temporary, &updated).map_err(io)?;
    std::fs::rename(&temporary, path).map_err(io)?;
    Ok(updated)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::fit::{DelayFit, StiffnessFit};

    const EXAMPLE: &str = include_str!("../../examples/cell.toml");

    fn measured() -> Identified {
        Identified {
            stiffness: StiffnessFit {
                stiffness: 7.0e5,
                range: [6.8e5, 7.1e5],
                rms: 0.05,
                points: 30,
            },
            delay: DelayFit {
                command_delay: 0.0418,
                held: false,
                bandwidth_hz: 18.9,
                gain: 7.0e5,
                rms: 0.05,
            },
            cycle: 0.008,
            face_depth: 0.002,
        }
    }

    fn parse(text: &str) -> RunConfig {
        RunConfig::parse(text, Path::new("/cell"), "cell.toml").expect("loads")
    }

    #[test]
    fn a_file_without_delay_gets_the_preset_with_the_measured_values() {
        let before = parse(EXAMPLE);
        assert!(before.delay.is_none());
        let preset = before.delay().expect("the preset");
        let text = with_identified(EXAMPLE, &preset, &measured(), "cell.toml").expect("updated");
        let after = parse(&text).delay.expect("a [delay] table now");
        assert!((after.transport_delay_ms - 33.8).abs() < 1e-9);
        assert_eq!(after.servo_bandwidth_hz, Some(18.9));
        assert_eq!(after.axial_stiffness_n_per_m, [6.8e5, 7.1e5]);
        assert_eq!(
            after.lateral_stiffness_n_per_m,
            preset.lateral_stiffness_n_per_m
        );
        assert_eq!(after.linear_shaping_lag_ms, preset.linear_shaping_lag_ms);
        assert_eq!(after.gain_margin, preset.gain_margin);
        // The rest of the file is as it was, comments and all, in order (the table goes
        // after the last one, before the file's trailing comments).
        let mut lines = text.lines();
        for line in EXAMPLE.lines() {
            assert!(lines.any(|l| l == line), "{line:?} lost:\n{text}");
        }
        // Written again, the table is updated in place, its comments not nested.
        let twice = with_identified(&text, &after, &measured(), "cell.toml").expect("again");
        assert_eq!(
            twice.lines().filter(|l| l.starts_with("[delay]")).count(),
            1
        );
        assert!(!twice.contains("(was: pegctl identify"), "{twice}");
    }

    #[test]
    fn an_arm_profile_and_a_file_that_is_not_toml_are_refused() {
        let preset = parse(EXAMPLE).delay().expect("the preset");
        let arm = crate::check::loop_settings::LoopSettings::paper().expect("the paper preset");
        assert!(matches!(
            with_identified(EXAMPLE, &arm, &measured(), "cell.toml"),
            Err(WriteError::ArmProfile { .. })
        ));
        assert!(matches!(
            with_identified("[robot\n", &preset, &measured(), "cell.toml"),
            Err(WriteError::Parse { .. })
        ));
    }
}
