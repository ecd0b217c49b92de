//! Atomic file replacement: a reader sees either the old file or the complete new one, never a partial write.

use crate::TrialError;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

static COUNTER: AtomicU64 = AtomicU64::new(0);

fn io<'a>(path: &'a Path, action: &'static str) -> impl FnOnce(std::io::Error) -> TrialError + 'a {
    move |source| TrialError::Io { path: path.display().to_string(), action, cause: source }
}

/// Writes `bytes` to `path` atomically: into a new temporary file in the same folder, which is synced to disk
/// and then renamed over `path` (the folder is synced too, on Unix). The folder must exist. On error the
/// temporary file is removed and `path` is left as it was.
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<(), TrialError> {
    let path = path.as_ref();
    let name = path.file_name().ok_or_else(|| TrialError::Inconsistent {
        path: path.display().to_string(),
        message: "not a file path (no file name)".into(),
    })?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".tmp.{}.{n}", std::process::id()));
    let tmp = dir.join(tmp_name);

    let result = (|| {
        let mut f = std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp).map_err(io(&tmp, "create"))?;
        f.write_all(bytes).map_err(io(&tmp, "write"))?;
        f.sync_all().map_err(io(&tmp, "sync"))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(io(path, "rename a temporary file to"))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
        return result;
    }
    #[cfg(unix)]
    {
        std::fs::File::open(dir).and_then(|d| d.sync_all()).map_err(io(dir, "sync folder"))?;
    }
    Ok(())
}
