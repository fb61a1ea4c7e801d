//! Human-edited TOML (`firmware_config/`): parsing whose errors name the file, the line and
//! the key, and the range checks every configuration uses. The tracker's configuration
//! ([`crate::config`]), the cameras ([`crate::source::camera`]) and the devices build on it.

use std::fmt::Display;
use std::path::{Path, PathBuf};

/// Why a configuration file was rejected. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The file is not valid TOML, or a key is unknown, missing or of the wrong type.
    #[error("{path}:{line}: key `{key}`: {message}")]
    Parse {
        path: PathBuf,
        /// The key, with its table (`filter.particles`), as far as it can be told.
        key: String,
        /// 1-based line of the problem.
        line: usize,
        message: String,
    },
    /// A value is out of range or inconsistent with another key.
    #[error("{path}: key `{key}`: {message}")]
    Invalid {
        path: PathBuf,
        key: String,
        message: String,
    },
}

impl ConfigError {
    /// The key the error is about (empty for I/O errors).
    pub fn key(&self) -> &str {
        match self {
            ConfigError::Io { .. } => "",
            ConfigError::Parse { key, .. } | ConfigError::Invalid { key, .. } => key,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Stage 1: the file as written.

/// The largest configuration file read (the shipped tracker file is 9 KB).
pub(crate) const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// The text of the file at `path`, at most [`MAX_CONFIG_BYTES`] of it.
///
/// # Errors
/// [`ConfigError::Io`] naming the file, also for one over the limit (a device that never ends
/// included).
pub(crate) fn read(path: &Path) -> Result<String, ConfigError> {
    read_small_text(path, MAX_CONFIG_BYTES).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// The text of a small file (a configuration, a model manifest): at most `cap` bytes are read,
/// and a longer file (or a device that never ends) is an error.
pub(crate) fn read_small_text(path: &Path, cap: u64) -> std::io::Result<String> {
    read_text_at_most(path, cap).map_err(|e| match e {
        TextRead::Io(e) => e,
        TextRead::TooLarge { .. } => {
            std::io::Error::other(format!("over {} KiB: too large for this file", cap >> 10))
        }
    })
}

/// Why [`read_text_at_most`] gave no text.
#[derive(Debug)]
pub(crate) enum TextRead {
    Io(std::io::Error),
    /// Over the cap: its size on disk when that is what said so, `None` when the read did.
    TooLarge {
        bytes: Option<u64>,
    },
}

/// The text of the file at `path` if it holds at most `cap` bytes: its size on disk is checked
/// first (a huge or sparse file is refused unread), then the read is bounded (a file that
/// grows, or a device that never ends, is cut one byte past the cap and refused).
pub(crate) fn read_text_at_most(path: &Path, cap: u64) -> Result<String, TextRead> {
    use std::io::Read as _;
    let file = std::fs::File::open(path).map_err(TextRead::Io)?;
    if let Ok(m) = file.metadata()
        && m.len() > cap
    {
        return Err(TextRead::TooLarge {
            bytes: Some(m.len()),
        });
    }
    let mut text = String::new();
    file.take(cap + 1)
        .read_to_string(&mut text)
        .map_err(TextRead::Io)?;
    if text.len() as u64 > cap {
        return Err(TextRead::TooLarge { bytes: None });
    }
    Ok(text)
}

/// Deserialize `text`, turning serde's error into one that names the file, line and key.
pub(crate) fn parse<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e: toml::de::Error| {
        let offset = e.span().map_or(0, |s| s.start);
        let (line, key) = key_at(text, offset, e.message());
        ConfigError::Parse {
            path: path.to_path_buf(),
            key,
            line,
            message: e.message().trim().to_string(),
        }
    })
}

/// The 1-based line of byte `offset` in `text` and the dotted key there: the table of the last
/// `[header]` at or before it, then the key of a `key = value` line or the field a "missing
/// field" message names.
fn key_at(text: &str, offset: usize, message: &str) -> (usize, String) {
    let offset = offset.min(text.len());
    let mut table = String::new();
    let mut line_no = 1;
    let mut key = None;
    let mut start = 0;
    for (i, line) in text.split_inclusive('\n').enumerate() {
        let trimmed = line.trim();
        if let Some(header) = trimmed.strip_prefix('[') {
            let name = header.split(']').next().unwrap_or("");
            table = name.trim_matches(['[', ' ']).to_string();
        }
        if offset < start + line.len() || start + line.len() == text.len() {
            line_no = i + 1;
            if !trimmed.starts_with('[')
                && let Some((k, _)) = trimmed.split_once('=')
            {
                key = Some(k.trim().trim_matches('"').to_string());
            }
            break;
        }
        start += line.len();
    }
    let missing = message
        .strip_prefix("missing field `")
        .and_then(|m| m.split('`').next());
    let leaf = missing.map(str::to_string).or(key);
    let full = match (table.is_empty(), leaf) {
        (true, Some(l)) => l,
        (false, Some(l)) => format!("{table}.{l}"),
        (true, None) => "(top level)".to_string(),
        (false, None) => table,
    };
    (line_no, full)
}

/// Range checks whose errors name the file and the key.
pub(crate) struct Checker<'a> {
    pub(crate) path: &'a Path,
}

impl Checker<'_> {
    pub(crate) fn invalid(&self, key: &str, message: String) -> ConfigError {
        ConfigError::Invalid {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            message,
        }
    }

    /// `value` in `[lo, hi]` (NaN never is).
    pub(crate) fn range<T: PartialOrd + Display + Copy>(
        &self,
        key: &str,
        value: T,
        lo: T,
        hi: T,
    ) -> Result<T, ConfigError> {
        if value >= lo && value <= hi {
            Ok(value)
        } else {
            Err(self.invalid(key, format!("must be in [{lo}, {hi}], got {value}")))
        }
    }

    /// `value` in `(0, hi]`.
    pub(crate) fn positive(&self, key: &str, value: f32, hi: f32) -> Result<f32, ConfigError> {
        if value > 0.0 && value <= hi {
            Ok(value)
        } else {
            Err(self.invalid(key, format!("must be in (0, {hi}], got {value}")))
        }
    }

    /// `value` in `[0, 1)`.
    pub(crate) fn below_one(&self, key: &str, value: f32) -> Result<f32, ConfigError> {
        if (0.0..1.0).contains(&value) {
            Ok(value)
        } else {
            Err(self.invalid(key, format!("must be in [0, 1), got {value}")))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(unix)]
    fn a_file_that_never_ends_is_no_configuration() {
        let e = read(Path::new("/dev/zero")).unwrap_err().to_string();
        assert!(
            e.contains("/dev/zero") && e.contains("over 1024 KiB"),
            "{e}"
        );
        let e = read_small_text(Path::new("/dev/zero"), 10)
            .unwrap_err()
            .to_string();
        assert!(e.contains("too large"), "{e}");
    }
}
