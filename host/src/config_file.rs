//! Strict TOML files, as `pegctl run`'s cell configuration (`controller::config`) and
//! the virtual cell's file (`tools`) both are: the file read, toml's own errors (which
//! name the key and show the line), and [`Checks`], which every value that parses goes
//! through before anything runs, each problem as `table.key: problem`.

use std::path::Path;

use serde::de::DeserializeOwned;

/// Why a strict TOML file (`pegctl run`'s configuration, the virtual cell's file)
/// cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file's path.
        path: String,
        /// The read error.
        source: std::io::Error,
    },
    /// Not TOML, a key missing or unknown, or a value of the wrong type: toml's message
    /// names the key and shows the line.
    #[error("{path}: {message}")]
    Parse {
        /// The file's path, or the name the text was parsed under.
        path: String,
        /// toml's message.
        message: String,
    },
    /// Values that parse but cannot be used, each as `table.key: problem` (with the
    /// line where the file can say it).
    #[error("{path}: {}", problems.join("; "))]
    Invalid {
        /// The file's path, or the name the text was parsed under.
        path: String,
        /// Each problem.
        problems: Vec<String>,
    },
}

/// The text of the file at `path`.
pub fn read(path: &Path) -> Result<String, ConfigFileError> {
    std::fs::read_to_string(path).map_err(|source| ConfigFileError::Read {
        path: path.display().to_string(),
        source,
    })
}

/// `text` parsed as a `T`; `name` labels errors.
pub fn parse<T: DeserializeOwned>(text: &str, name: &str) -> Result<T, ConfigFileError> {
    toml::from_str(text).map_err(|e| ConfigFileError::Parse {
        path: name.to_string(),
        message: e.to_string().trim_end().to_string(),
    })
}

/// Collects `(table.key, problem)`; each check says whether the value passed it.
#[derive(Debug, Default)]
pub struct Checks(Vec<(String, String)>);

impl Checks {
    /// `key` has `problem`.
    pub fn fail(&mut self, key: &str, problem: impl std::fmt::Display) {
        self.0.push((key.to_string(), problem.to_string()));
    }

    /// `x` is a finite number.
    pub fn finite(&mut self, key: &str, x: f64) -> bool {
        if x.is_finite() {
            true
        } else {
            self.fail(key, format!("must be a finite number, got {x}"));
            false
        }
    }

    /// `x` is finite and above zero.
    pub fn positive(&mut self, key: &str, x: f64) -> bool {
        if !self.finite(key, x) {
            return false;
        }
        if x <= 0.0 {
            self.fail(key, format!("must be positive, got {x}"));
            return false;
        }
        true
    }

    /// Each `(key, x)` is finite and above zero.
    pub fn all_positive<'a>(&mut self, values: impl IntoIterator<Item = (&'a str, f64)>) {
        for (key, x) in values {
            self.positive(key, x);
        }
    }

    /// `x` is finite and not below zero.
    pub fn non_negative(&mut self, key: &str, x: f64) -> bool {
        if !self.finite(key, x) {
            return false;
        }
        if x < 0.0 {
            self.fail(key, format!("must not be negative, got {x}"));
            return false;
        }
        true
    }

    /// `x` is not above `max`.
    pub fn at_most(&mut self, key: &str, x: f64, max: f64) {
        if x > max {
            self.fail(key, format!("must be at most {max}, got {x}"));
        }
    }

    /// `x` is not above `max`, the bound's reason given as `why`.
    pub fn at_most_because(&mut self, key: &str, x: f64, max: f64, why: &str) {
        if x > max {
            self.fail(key, format!("must be at most {max} ({why}), got {x}"));
        }
    }

    /// Every one of `xs` is finite (the first that is not is named).
    pub fn all_finite(&mut self, key: &str, xs: &[f64]) {
        if let Some(x) = xs.iter().find(|x| !x.is_finite()) {
            self.fail(key, format!("must be finite numbers, got {x}"));
        }
    }

    /// Nothing failed, or every problem as `table.key: problem`, in the order found,
    /// in an [`ConfigFileError::Invalid`] labelled `name`.
    pub fn finish(self, name: &str) -> Result<(), ConfigFileError> {
        self.finish_as(name, |key, problem| format!("{key}: {problem}"))
    }

    /// As [`Checks::finish`], with the line of each key in `text` where
    /// [`line_of`] finds it: `table.key (line n): problem`.
    pub fn finish_with_lines(self, name: &str, text: &str) -> Result<(), ConfigFileError> {
        self.finish_as(name, |key, problem| match line_of(text, key) {
            Some(line) => format!("{key} (line {line}): {problem}"),
            None => format!("{key}: {problem}"),
        })
    }

    fn finish_as(
        self,
        name: &str,
        line: impl Fn(&str, &str) -> String,
    ) -> Result<(), ConfigFileError> {
        if self.0.is_empty() {
            return Ok(());
        }
        Err(ConfigFileError::Invalid {
            path: name.to_string(),
            problems: self.0.iter().map(|(key, p)| line(key, p)).collect(),
        })
    }
}

/// The 1-based line of `table.key` (or `table.key.field`, an inline table's field, which
/// is reported at its key) in `text`: the first `key =` after the `[table]` header.
pub fn line_of(text: &str, path: &str) -> Option<usize> {
    let mut parts = path.split('.');
    let (table, key) = (parts.next()?, parts.next()?);
    let mut inside = false;
    for (n, line) in text.lines().enumerate() {
        let line = line.trim_start();
        if let Some(rest) = line.strip_prefix('[') {
            inside = rest.split(']').next().map(str::trim) == Some(table);
        } else if inside
            && line
                .strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with('='))
        {
            return Some(n + 1);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_of_finds_keys_in_their_table() {
        let text = "[a]\nx = 1\n[b]\nxx = 2\nx = 3\nc = { y = 1 }\n";
        assert_eq!(line_of(text, "a.x"), Some(2));
        assert_eq!(line_of(text, "b.x"), Some(5));
        assert_eq!(line_of(text, "b.c.y"), Some(6));
        assert_eq!(line_of(text, "c.x"), None);
    }
}
