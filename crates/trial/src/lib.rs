//! Trial folders of canetwin: measured and simulated runs of the seed meter in one format
//! (`shared/spec/trial-format.md`, format `canetwin-trial/1`), condition tables, and the published reference
//! values of Wang et al. 2022.
//!
//! A trial folder holds:
//!
//! | file | required | type |
//! |---|---|---|
//! | `trial.toml` | yes | [`TrialMeta`] |
//! | `fills.csv` | yes | [`FillRow`] |
//! | `hall.csv` | no | [`HallRow`] |
//! | `drive.csv` | no | [`DriveRow`] |
//! | `profile.csv` (or the file named by `[run] profile`) | no | [`Profile`] |
//! | `row.csv` | no | [`LandingRow`] |
//!
//! [`Trial::read`] and [`Trial::write`] handle a whole folder; each file also has its own `parse_*` (from
//! text), `read_*`, `*_to_csv` and `write_*` functions. Units are SI (s, m, m/s, Pa, N·m) except where a
//! name says otherwise (`_deg` degrees, `_rpm` rev/min, `_kmh` km/h); rates are fractions 0..1.
//!
//! Reading never guesses: the first problem is an error ([`TrialError`]) that names the file, the line
//! (and column for TOML) and the key or CSV column. Writing checks that every file reads back exactly as
//! given before anything is written, and replaces files atomically ([`write_atomic`]).

mod atomic;
mod conditions;
mod error;
mod meta;
mod records;
pub mod reference;
mod table;
mod trial;

pub use atomic::write_atomic;
pub use conditions::{
    CONDITION_COLUMNS, ConditionRow, conditions_to_csv, parse_conditions, read_conditions, write_conditions,
};
pub use error::{CellProblem, HeaderProblem, TrialError};
pub use meta::{DEFAULT_ACTIVE_STATE, Device, FORMAT, Format, Provenance, Repose, Run, TrialKind, TrialMeta, files};
pub use records::{
    DriveRow, FillRow, HallRow, LandingRow, Profile, ProfileQuantity, ProfileRow, drive_to_csv, fills_to_csv,
    hall_to_csv, parse_drive, parse_fills, parse_hall, parse_profile, parse_row, profile_to_csv, read_drive,
    read_fills, read_hall, read_profile, read_row, row_to_csv, write_drive, write_fills, write_hall, write_profile,
    write_row,
};
pub use trial::Trial;
