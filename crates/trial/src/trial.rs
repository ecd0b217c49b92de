//! A whole trial folder.

use crate::atomic::write_atomic;
use crate::meta::files;
use crate::records::{
    DriveRow, FillRow, HallRow, LandingRow, Profile, drive_csv_named, fills_csv_named, hall_csv_named,
    parse_drive_bytes, parse_fills_bytes, parse_hall_bytes, parse_profile_bytes, parse_row_bytes, profile_csv_named,
    read_bytes, row_csv_named,
};
use crate::{TrialError, TrialMeta};
use std::path::{Path, PathBuf};

/// One run of the seed meter, measured or simulated: the contents of a trial folder.
#[derive(Clone, Debug, PartialEq)]
pub struct Trial {
    /// `trial.toml` (required).
    pub meta: TrialMeta,
    /// `fills.csv` (required): one row per counted rake bar, in time order.
    pub fills: Vec<FillRow>,
    /// `hall.csv` (optional): Hall-sensor rising edges.
    pub hall: Option<Vec<HallRow>>,
    /// `drive.csv` (optional): logged controller and hydraulic signals.
    pub drive: Option<Vec<DriveRow>>,
    /// The speed profile (optional): the file named by `[run] profile`, else `profile.csv`.
    pub profile: Option<Profile>,
    /// `row.csv` (optional): where billets landed along the row.
    pub row: Option<Vec<LandingRow>>,
}

fn label(path: &Path) -> String {
    path.display().to_string()
}

/// The file's bytes, or `None` if it does not exist.
fn read_optional(path: &Path) -> Result<Option<Vec<u8>>, TrialError> {
    match read_bytes(path) {
        Ok(b) => Ok(Some(b)),
        Err(TrialError::MissingFile { .. }) => Ok(None),
        Err(e) => Err(e),
    }
}

/// A ground-speed profile that the run follows needs `[run] ratio_rpm_per_kmh`.
fn check_profile_ratio(
    meta: &TrialMeta,
    profile: Option<&Profile>,
    toml_path: &str,
    toml_text: &str,
) -> Result<(), TrialError> {
    if let (Some(name), Some(p)) = (&meta.run.profile, profile)
        && p.quantity.is_ground_speed()
        && meta.run.ratio_rpm_per_kmh.is_none()
    {
        return Err(TrialMeta::invalid_in(
            toml_path,
            toml_text,
            "run.ratio_rpm_per_kmh",
            format!("`{name}` gives `{}`; a ground-speed profile needs `ratio_rpm_per_kmh`", p.quantity.column()),
        ));
    }
    Ok(())
}

impl Trial {
    /// Reads a trial folder: `trial.toml` and `fills.csv` are required, the other files are read when
    /// present. The profile is the file named by `[run] profile` (then required), else `profile.csv` if
    /// present. `bar_index` in `fills.csv` and `row.csv` is checked against `[device] rake_bars_on_chain`,
    /// and a ground-speed profile named by `[run] profile` needs `[run] ratio_rpm_per_kmh`. The first error
    /// stops reading.
    pub fn read(dir: impl AsRef<Path>) -> Result<Self, TrialError> {
        let dir = dir.as_ref();
        let toml_path = dir.join(files::TRIAL_TOML);
        let toml_text = std::fs::read_to_string(&toml_path).map_err(|source| match source.kind() {
            std::io::ErrorKind::NotFound => TrialError::MissingFile { path: label(&toml_path) },
            _ => TrialError::Io { path: label(&toml_path), action: "read", cause: source },
        })?;
        let meta = TrialMeta::from_toml_str(&label(&toml_path), &toml_text)?;
        let bars = meta.device.rake_bars_on_chain;

        let p = dir.join(files::FILLS_CSV);
        let fills = parse_fills_bytes(&label(&p), &read_bytes(&p)?, bars, Some(meta.run.chain_start_s))?;
        let p = dir.join(files::HALL_CSV);
        let hall = read_optional(&p)?.map(|b| parse_hall_bytes(&label(&p), &b)).transpose()?;
        let p = dir.join(files::DRIVE_CSV);
        let drive = read_optional(&p)?.map(|b| parse_drive_bytes(&label(&p), &b)).transpose()?;
        let p = dir.join(meta.run.profile_file());
        let bytes = if meta.run.profile.is_some() { Some(read_bytes(&p)?) } else { read_optional(&p)? };
        let profile = bytes.map(|b| parse_profile_bytes(&label(&p), &b)).transpose()?;
        let p = dir.join(files::ROW_CSV);
        let row = read_optional(&p)?.map(|b| parse_row_bytes(&label(&p), &b, bars)).transpose()?;

        check_profile_ratio(&meta, profile.as_ref(), &label(&toml_path), &toml_text)?;
        Ok(Self { meta, fills, hall, drive, profile, row })
    }

    /// Writes the trial into `dir` (created if needed). Everything is formatted and checked first (each file
    /// must read back exactly as given, and the files must agree with each other), so an invalid trial
    /// writes nothing. Each file is then written with [`write_atomic`], `trial.toml` last. Optional files
    /// of the folder layout that this trial does not have (`hall.csv`, `drive.csv`, `row.csv`, and
    /// `profile.csv` when there is no profile) are removed, so that reading the folder gives this trial back.
    pub fn write(&self, dir: impl AsRef<Path>) -> Result<(), TrialError> {
        let dir = dir.as_ref();
        let bars = self.meta.device.rake_bars_on_chain;
        let toml_path = dir.join(files::TRIAL_TOML);
        let toml_text = self.meta.to_toml_named(&label(&toml_path))?;
        if let (Some(name), None) = (&self.meta.run.profile, &self.profile) {
            return Err(TrialError::Inconsistent {
                path: label(&toml_path),
                message: format!("`run.profile` names `{name}` but the trial has no profile"),
            });
        }
        check_profile_ratio(&self.meta, self.profile.as_ref(), &label(&toml_path), &toml_text)?;

        let mut out: Vec<(PathBuf, String)> = Vec::new();
        let mut stale: Vec<PathBuf> = Vec::new();
        let p = dir.join(files::FILLS_CSV);
        // What `read` would refuse (a bar counted before the chain started, too) is not written.
        let fills = fills_csv_named(&label(&p), &self.fills, bars, Some(self.meta.run.chain_start_s))?;
        out.push((p.clone(), fills));
        let p = dir.join(files::HALL_CSV);
        match &self.hall {
            Some(rows) => out.push((p.clone(), hall_csv_named(&label(&p), rows)?)),
            None => stale.push(p),
        }
        let p = dir.join(files::DRIVE_CSV);
        match &self.drive {
            Some(rows) => out.push((p.clone(), drive_csv_named(&label(&p), rows)?)),
            None => stale.push(p),
        }
        let p = dir.join(self.meta.run.profile_file());
        match &self.profile {
            Some(profile) => out.push((p.clone(), profile_csv_named(&label(&p), profile)?)),
            None => stale.push(p),
        }
        let p = dir.join(files::ROW_CSV);
        match &self.row {
            Some(rows) => out.push((p.clone(), row_csv_named(&label(&p), rows, bars)?)),
            None => stale.push(p),
        }
        out.push((toml_path, toml_text));

        std::fs::create_dir_all(dir).map_err(|source| TrialError::Io {
            path: label(dir),
            action: "create folder",
            cause: source,
        })?;
        let last = out.len() - 1;
        for (i, (path, text)) in out.iter().enumerate() {
            if i == last {
                for s in &stale {
                    match std::fs::remove_file(s) {
                        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                            return Err(TrialError::Io { path: label(s), action: "remove stale file", cause: e });
                        }
                        _ => {}
                    }
                }
            }
            write_atomic(path, text.as_bytes())?;
        }
        Ok(())
    }
}
