//! Output files: written to a temporary name in the same folder, then renamed, so that a reader or an
//! interrupted run never sees a half-written file.

use anyhow::{Context, Result};
use std::path::Path;

/// Creates the output folder (and parents) if needed.
pub fn ensure_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create output folder {}", dir.display()))
}

/// Writes `bytes` to `path` atomically (temporary file in the same folder + fsync + rename), as the
/// trial format does.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    canetwin_trial::write_atomic(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

/// Writes a value as pretty JSON, atomically.
pub fn write_json(path: &Path, v: &impl serde::Serialize) -> Result<()> {
    let mut s = serde_json::to_string_pretty(v)?;
    s.push('\n');
    write_atomic(path, s.as_bytes())
}

/// A flag's time span: `s` seconds, finite, positive and within what [`std::time::Duration`] holds
/// (about 5.8e11 years), else an error naming `flag`.
pub fn duration_flag(flag: &str, s: f64) -> Result<std::time::Duration> {
    if !(s.is_finite() && s > 0.0) {
        anyhow::bail!("{flag} must be > 0 s (got {s})");
    }
    std::time::Duration::try_from_secs_f64(s).map_err(|_| anyhow::anyhow!("{flag}: {s} s is too long a time"))
}
