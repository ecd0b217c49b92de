//! TOML configuration helpers: parse with serde, and report every error with the file, line and key.

use serde::de::DeserializeOwned;
use std::path::Path;

/// A configuration error that names the file, the line and the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: cannot read: {cause}")]
    Io {
        /// File.
        path: String,
        /// Cause (in the message, so not also the error's `source()`: a chain printed it twice).
        cause: std::io::Error,
    },
    /// Syntax error, unknown key, wrong type or missing key (toml/serde's message names the key).
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        /// File.
        path: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// A value that parses but is not admissible.
    #[error("{path}:{line}: `{key}`: {message}")]
    Invalid {
        /// File.
        path: String,
        /// 1-based line of the key (or of its table when the key was left at its default).
        line: usize,
        /// Dotted key.
        key: String,
        /// What is wrong and what is allowed.
        message: String,
    },
}

/// A parsed configuration with its source text, for locating keys in later validation errors.
#[derive(Clone, Debug)]
pub struct Source {
    /// File name as given.
    pub path: String,
    /// Full text.
    pub text: String,
}

impl Source {
    /// Reads a file.
    pub fn read(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Io { path: path.display().to_string(), cause: source })?;
        Ok(Self { path: path.display().to_string(), text })
    }

    /// Text with a name (for embedded defaults and tests).
    pub fn from_text(path: &str, text: &str) -> Self {
        Self { path: path.into(), text: text.into() }
    }

    /// Deserialises the text.
    pub fn parse<T: DeserializeOwned>(&self) -> Result<T, ConfigError> {
        toml::from_str(&self.text).map_err(|e| {
            let (line, column) = e.span().map(|s| line_col(&self.text, s.start)).unwrap_or((1, 1));
            ConfigError::Parse { path: self.path.clone(), line, column, message: e.message().trim().to_string() }
        })
    }

    /// An [`ConfigError::Invalid`] for the dotted `key` (e.g. `impact.radius_m`), located in the text.
    pub fn invalid(&self, key: &str, message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            path: self.path.clone(),
            line: locate_key(&self.text, key),
            key: key.into(),
            message: message.into(),
        }
    }
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map(|l| l.chars().count()).unwrap_or(0) + 1;
    (line, col)
}

/// 1-based line of `table.key` in TOML text: the key's line within its `[table]`, else the table's
/// header, else 1.
pub fn locate_key(text: &str, dotted: &str) -> usize {
    let (table, key) = match dotted.rsplit_once('.') {
        Some((t, k)) => (t, k),
        None => ("", dotted),
    };
    let mut current = String::new();
    let mut header_line = None;
    for (n, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.starts_with('[') {
            current = line.trim_matches(|c| c == '[' || c == ']').trim().to_string();
            if current == table {
                header_line = Some(n + 1);
            }
            continue;
        }
        if current == table
            && let Some((k, _)) = line.split_once('=')
            && k.trim().trim_matches('"') == key
        {
            return n + 1;
        }
    }
    header_line.unwrap_or(1)
}

/// Reads and parses a TOML file into `T`.
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<(T, Source), ConfigError> {
    let src = Source::read(path)?;
    let v = src.parse()?;
    Ok((v, src))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize, Debug)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct T {
        a: A,
    }
    #[derive(serde::Deserialize, Debug)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct A {
        x: f64,
    }

    #[test]
    fn unknown_key_names_line_and_key() {
        let s = Source::from_text("c.toml", "[a]\nx = 1.0\ny = 2.0\n");
        let e = s.parse::<T>().unwrap_err().to_string();
        assert!(e.starts_with("c.toml:3:"), "{e}");
        assert!(e.contains("unknown field `y`"), "{e}");
    }

    #[test]
    fn invalid_value_is_located() {
        let s = Source::from_text("c.toml", "# c\n[a]\n\nx = -1.0\n");
        let e = s.invalid("a.x", "must be > 0").to_string();
        assert_eq!(e, "c.toml:4: `a.x`: must be > 0");
    }
}
