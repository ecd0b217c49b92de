//! The CSV files of a trial folder: record types, readers and writers.
//!
//! Common rules (see `shared/spec/trial-format.md`): a header row is required; columns may come in any order;
//! a column the file does not admit, a duplicated column or a missing required column is an error; cells are
//! trimmed; an empty cell of an optional column is `None`, of a required column an error; numbers must be
//! finite; counts and indices are whole numbers >= 0 (`3` or `3.0`); `t_s` never decreases from row to row
//! (equal times are allowed). Every error names the file, the line (header = line 1) and the column, and
//! reading stops at the first error.
//!
//! Writers write the header with the required columns and only those optional columns that at least one
//! row has, numbers with `f64`'s `Display` (which round-trips exactly), and check that the text reads back
//! exactly as given before anything is written; files are written with [`write_atomic`].

use crate::TrialError;
use crate::atomic::write_atomic;
use crate::error::{CellProblem, HeaderProblem};
use crate::meta::files;
use crate::table::{Out, Table, TimeOrder, num, opt_int, opt_num, same};
use std::path::Path;

/// Reads a whole file; an absent file is [`TrialError::MissingFile`].
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>, TrialError> {
    std::fs::read(path).map_err(|source| {
        let p = path.display().to_string();
        if source.kind() == std::io::ErrorKind::NotFound {
            TrialError::MissingFile { path: p }
        } else {
            TrialError::Io { path: p, action: "read", cause: source }
        }
    })
}

fn label(path: &Path) -> String {
    path.display().to_string()
}

// ---------------------------------------------------------------------------------------------------------
// fills.csv

/// One row of `fills.csv`: one counted rake bar.
#[derive(Clone, Debug, PartialEq)]
pub struct FillRow {
    /// Time the bar crossed the counting line, s on the trial's clock.
    pub t_s: f64,
    /// Which bar, `0..rake_bars_on_chain` in chain order.
    pub bar_index: u32,
    /// Billets the bar carried, count.
    pub count: u32,
    /// Chain speed at that time, m/s (optional column).
    pub chain_speed_mps: Option<f64>,
    /// Billets left in the box at that time, count (optional column).
    pub box_remaining: Option<u32>,
}

const FILL_COLUMNS: [&str; 5] = ["t_s", "bar_index", "count", "chain_speed_mps", "box_remaining"];

/// Parses `fills.csv` text (`path` names it in errors); `bar_index` must be below `rake_bars_on_chain`.
pub fn parse_fills(path: &str, text: &str, rake_bars_on_chain: u32) -> Result<Vec<FillRow>, TrialError> {
    parse_fills_bytes(path, text.as_bytes(), rake_bars_on_chain, None)
}

/// `fills.csv` bytes; with `chain_start_s` (a trial's `[run]`), a bar counted before it is an error.
pub(crate) fn parse_fills_bytes(
    path: &str,
    bytes: &[u8],
    rake_bars_on_chain: u32,
    chain_start_s: Option<f64>,
) -> Result<Vec<FillRow>, TrialError> {
    let table = Table::parse(path, bytes, &FILL_COLUMNS, &FILL_COLUMNS[..3])?;
    let mut order = TimeOrder::default();
    let mut rows = Vec::new();
    for c in table.rows() {
        let t_s = c.f64_req("t_s")?;
        order.check(&c, "t_s", t_s)?;
        if let Some(start) = chain_start_s
            && t_s < start
        {
            return Err(c.error("t_s", CellProblem::BeforeChainStart { t_s, chain_start_s: start }));
        }
        let bar_index = c.bar_check("bar_index", c.u32_req("bar_index")?, rake_bars_on_chain)?;
        let count = c.u32_req("count")?;
        let chain_speed_mps = c.f64_opt("chain_speed_mps")?;
        let box_remaining = c.u32_opt("box_remaining")?;
        rows.push(FillRow { t_s, bar_index, count, chain_speed_mps, box_remaining });
    }
    Ok(rows)
}

/// Reads a `fills.csv` file.
pub fn read_fills(path: impl AsRef<Path>, rake_bars_on_chain: u32) -> Result<Vec<FillRow>, TrialError> {
    let path = path.as_ref();
    parse_fills_bytes(&label(path), &read_bytes(path)?, rake_bars_on_chain, None)
}

/// `fills.csv` text for `rows`, checked to read back exactly.
pub fn fills_to_csv(rows: &[FillRow], rake_bars_on_chain: u32) -> Result<String, TrialError> {
    fills_csv_named(files::FILLS_CSV, rows, rake_bars_on_chain, None)
}

/// `fills.csv` text for `rows`, checked to read back exactly (`path` names it in errors); with
/// `chain_start_s` (the trial's `[run]`), the read-back refuses what a trial's reader would: a bar counted
/// before the chain started.
pub(crate) fn fills_csv_named(
    path: &str,
    rows: &[FillRow],
    rake_bars_on_chain: u32,
    chain_start_s: Option<f64>,
) -> Result<String, TrialError> {
    let speed = rows.iter().any(|r| r.chain_speed_mps.is_some());
    let remaining = rows.iter().any(|r| r.box_remaining.is_some());
    let mut header = vec!["t_s", "bar_index", "count"];
    if speed {
        header.push("chain_speed_mps");
    }
    if remaining {
        header.push("box_remaining");
    }
    let mut out = Out::new(path, &header)?;
    for r in rows {
        let mut f = vec![num(r.t_s), r.bar_index.to_string(), r.count.to_string()];
        if speed {
            f.push(opt_num(r.chain_speed_mps));
        }
        if remaining {
            f.push(opt_int(r.box_remaining));
        }
        out.row(f)?;
    }
    let text = out.finish()?;
    same(path, rows, &parse_fills_bytes(path, text.as_bytes(), rake_bars_on_chain, chain_start_s)?)?;
    Ok(text)
}

/// Writes a `fills.csv` file atomically.
pub fn write_fills(path: impl AsRef<Path>, rows: &[FillRow], rake_bars_on_chain: u32) -> Result<(), TrialError> {
    let path = path.as_ref();
    write_atomic(path, fills_csv_named(&label(path), rows, rake_bars_on_chain, None)?.as_bytes())
}

// ---------------------------------------------------------------------------------------------------------
// hall.csv

/// One row of `hall.csv`: one rising edge of the Hall sensor.
#[derive(Clone, Debug, PartialEq)]
pub struct HallRow {
    /// Time of the edge, s on the trial's clock.
    pub t_s: f64,
}

const HALL_COLUMNS: [&str; 1] = ["t_s"];

/// Parses `hall.csv` text (`path` names it in errors).
pub fn parse_hall(path: &str, text: &str) -> Result<Vec<HallRow>, TrialError> {
    parse_hall_bytes(path, text.as_bytes())
}

pub(crate) fn parse_hall_bytes(path: &str, bytes: &[u8]) -> Result<Vec<HallRow>, TrialError> {
    let table = Table::parse(path, bytes, &HALL_COLUMNS, &HALL_COLUMNS)?;
    let mut order = TimeOrder::default();
    let mut rows = Vec::new();
    for c in table.rows() {
        let t_s = c.f64_req("t_s")?;
        order.check(&c, "t_s", t_s)?;
        rows.push(HallRow { t_s });
    }
    Ok(rows)
}

/// Reads a `hall.csv` file.
pub fn read_hall(path: impl AsRef<Path>) -> Result<Vec<HallRow>, TrialError> {
    let path = path.as_ref();
    parse_hall_bytes(&label(path), &read_bytes(path)?)
}

/// `hall.csv` text for `rows`, checked to read back exactly.
pub fn hall_to_csv(rows: &[HallRow]) -> Result<String, TrialError> {
    hall_csv_named(files::HALL_CSV, rows)
}

pub(crate) fn hall_csv_named(path: &str, rows: &[HallRow]) -> Result<String, TrialError> {
    let mut out = Out::new(path, &HALL_COLUMNS)?;
    for r in rows {
        out.row([num(r.t_s)])?;
    }
    let text = out.finish()?;
    same(path, rows, &parse_hall(path, &text)?)?;
    Ok(text)
}

/// Writes a `hall.csv` file atomically.
pub fn write_hall(path: impl AsRef<Path>, rows: &[HallRow]) -> Result<(), TrialError> {
    let path = path.as_ref();
    write_atomic(path, hall_csv_named(&label(path), rows)?.as_bytes())
}

// ---------------------------------------------------------------------------------------------------------
// drive.csv

/// One row of `drive.csv`: logged controller and hydraulic signals at one time. Every signal is optional
/// (absent column or empty cell).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DriveRow {
    /// Time, s on the trial's clock.
    pub t_s: f64,
    /// Drive-wheel speed setpoint, rev/min.
    pub setpoint_rpm: Option<f64>,
    /// Drive-wheel speed as estimated by the controller (e.g. from the Hall sensor), rev/min.
    pub estimated_rpm: Option<f64>,
    /// Drive-wheel speed as it really was (simulation, or a reference sensor), rev/min.
    pub true_rpm: Option<f64>,
    /// Hydraulic pressure, Pa.
    pub pressure_pa: Option<f64>,
    /// Valve command, dimensionless as logged by the controller (e.g. 0..1 of full opening).
    pub valve_command: Option<f64>,
    /// Load torque on the drive, N·m.
    pub load_torque_nm: Option<f64>,
    /// Chain speed, m/s.
    pub chain_speed_mps: Option<f64>,
    /// Ground speed of the planter, m/s.
    pub ground_speed_mps: Option<f64>,
}

const DRIVE_COLUMNS: [&str; 9] = [
    "t_s",
    "setpoint_rpm",
    "estimated_rpm",
    "true_rpm",
    "pressure_pa",
    "valve_command",
    "load_torque_nm",
    "chain_speed_mps",
    "ground_speed_mps",
];

impl DriveRow {
    fn signals(&self) -> [Option<f64>; 8] {
        [
            self.setpoint_rpm,
            self.estimated_rpm,
            self.true_rpm,
            self.pressure_pa,
            self.valve_command,
            self.load_torque_nm,
            self.chain_speed_mps,
            self.ground_speed_mps,
        ]
    }
}

/// Parses `drive.csv` text (`path` names it in errors).
pub fn parse_drive(path: &str, text: &str) -> Result<Vec<DriveRow>, TrialError> {
    parse_drive_bytes(path, text.as_bytes())
}

pub(crate) fn parse_drive_bytes(path: &str, bytes: &[u8]) -> Result<Vec<DriveRow>, TrialError> {
    let table = Table::parse(path, bytes, &DRIVE_COLUMNS, &DRIVE_COLUMNS[..1])?;
    let mut order = TimeOrder::default();
    let mut rows = Vec::new();
    for c in table.rows() {
        let t_s = c.f64_req("t_s")?;
        order.check(&c, "t_s", t_s)?;
        rows.push(DriveRow {
            t_s,
            setpoint_rpm: c.f64_opt("setpoint_rpm")?,
            estimated_rpm: c.f64_opt("estimated_rpm")?,
            true_rpm: c.f64_opt("true_rpm")?,
            pressure_pa: c.f64_opt("pressure_pa")?,
            valve_command: c.f64_opt("valve_command")?,
            load_torque_nm: c.f64_opt("load_torque_nm")?,
            chain_speed_mps: c.f64_opt("chain_speed_mps")?,
            ground_speed_mps: c.f64_opt("ground_speed_mps")?,
        });
    }
    Ok(rows)
}

/// Reads a `drive.csv` file.
pub fn read_drive(path: impl AsRef<Path>) -> Result<Vec<DriveRow>, TrialError> {
    let path = path.as_ref();
    parse_drive_bytes(&label(path), &read_bytes(path)?)
}

/// `drive.csv` text for `rows`, checked to read back exactly.
pub fn drive_to_csv(rows: &[DriveRow]) -> Result<String, TrialError> {
    drive_csv_named(files::DRIVE_CSV, rows)
}

pub(crate) fn drive_csv_named(path: &str, rows: &[DriveRow]) -> Result<String, TrialError> {
    let present: Vec<usize> = (0..8).filter(|&i| rows.iter().any(|r| r.signals()[i].is_some())).collect();
    let header: Vec<&str> = std::iter::once("t_s").chain(present.iter().map(|&i| DRIVE_COLUMNS[i + 1])).collect();
    let mut out = Out::new(path, &header)?;
    for r in rows {
        let s = r.signals();
        out.row(std::iter::once(num(r.t_s)).chain(present.iter().map(|&i| opt_num(s[i]))))?;
    }
    let text = out.finish()?;
    same(path, rows, &parse_drive(path, &text)?)?;
    Ok(text)
}

/// Writes a `drive.csv` file atomically.
pub fn write_drive(path: impl AsRef<Path>, rows: &[DriveRow]) -> Result<(), TrialError> {
    let path = path.as_ref();
    write_atomic(path, drive_csv_named(&label(path), rows)?.as_bytes())
}

// ---------------------------------------------------------------------------------------------------------
// profile.csv

/// What a speed profile gives: the one value column of `profile.csv`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProfileQuantity {
    /// Column `rpm`: drive-wheel speed, rev/min.
    Rpm,
    /// Column `ground_speed_kmh`: ground speed, km/h (1 km/h = 1/3.6 m/s); turned into chain speed with
    /// `[run] ratio_rpm_per_kmh`.
    GroundSpeedKmh,
    /// Column `ground_speed_mps`: ground speed, m/s (1 m/s = 3.6 km/h); turned into chain speed with
    /// `[run] ratio_rpm_per_kmh`.
    GroundSpeedMps,
}

impl ProfileQuantity {
    /// All quantities, in the order of their columns in the spec.
    pub const ALL: [Self; 3] = [Self::Rpm, Self::GroundSpeedKmh, Self::GroundSpeedMps];

    /// The CSV column name.
    pub fn column(self) -> &'static str {
        match self {
            Self::Rpm => "rpm",
            Self::GroundSpeedKmh => "ground_speed_kmh",
            Self::GroundSpeedMps => "ground_speed_mps",
        }
    }

    /// Whether this is a ground speed (which needs `[run] ratio_rpm_per_kmh` to drive the chain).
    pub fn is_ground_speed(self) -> bool {
        self != Self::Rpm
    }

    /// The largest value a profile row may give, in the quantity's unit, and how an error says it: the
    /// twin's setpoint limit of 1000 rev/min, and 100 km/h (27.8 m/s) of ground speed, far beyond a
    /// planter's.
    pub fn admitted(self) -> (f64, &'static str) {
        match self {
            Self::Rpm => (1000.0, "0 to 1000 rev/min"),
            Self::GroundSpeedKmh => (100.0, "0 to 100 km/h"),
            Self::GroundSpeedMps => (100.0 / 3.6, "0 to 27.8 m/s"),
        }
    }
}

/// One row of a speed profile.
#[derive(Clone, Debug, PartialEq)]
pub struct ProfileRow {
    /// Time, s on the trial's clock.
    pub t_s: f64,
    /// The value of the profile's [`ProfileQuantity`], in that quantity's unit (rev/min, km/h or m/s).
    pub value: f64,
    /// Machine state (the meter runs where it equals `[run] active_state`); `None` when the column is
    /// absent or the cell empty. Reading trims surrounding spaces.
    pub state: Option<String>,
}

/// A speed profile: `profile.csv` (or the file named by `[run] profile`).
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    /// Which column the values come from.
    pub quantity: ProfileQuantity,
    /// The rows in time order.
    pub rows: Vec<ProfileRow>,
}

const PROFILE_COLUMNS: [&str; 5] = ["t_s", "rpm", "ground_speed_kmh", "ground_speed_mps", "state"];

/// Parses profile text (`path` names it in errors): `t_s`, exactly one of `rpm`, `ground_speed_kmh`,
/// `ground_speed_mps`, and optionally `state`.
pub fn parse_profile(path: &str, text: &str) -> Result<Profile, TrialError> {
    parse_profile_bytes(path, text.as_bytes())
}

pub(crate) fn parse_profile_bytes(path: &str, bytes: &[u8]) -> Result<Profile, TrialError> {
    let table = Table::parse(path, bytes, &PROFILE_COLUMNS, &PROFILE_COLUMNS[..1])?;
    let present: Vec<ProfileQuantity> = ProfileQuantity::ALL.into_iter().filter(|q| table.has(q.column())).collect();
    let quantity = match present.as_slice() {
        [q] => *q,
        [] => {
            return Err(TrialError::Header {
                path: table.path().into(),
                column: "rpm | ground_speed_kmh | ground_speed_mps".into(),
                problem: HeaderProblem::MissingOneOf,
            });
        }
        [first, second, ..] => {
            return Err(TrialError::Header {
                path: table.path().into(),
                column: second.column().into(),
                problem: HeaderProblem::Conflicting { other: first.column().into() },
            });
        }
    };
    let mut order = TimeOrder::default();
    let mut rows = Vec::new();
    for c in table.rows() {
        let t_s = c.f64_req("t_s")?;
        order.check(&c, "t_s", t_s)?;
        let value = c.f64_req(quantity.column())?;
        let (max, allowed) = quantity.admitted();
        if !(0.0..=max).contains(&value) {
            return Err(c.error(quantity.column(), CellProblem::OutOfRange { text: value.to_string(), allowed }));
        }
        let state = c.str_opt("state")?;
        rows.push(ProfileRow { t_s, value, state });
    }
    if rows.len() < 2 {
        return Err(TrialError::Csv {
            path: table.path().into(),
            line: 1 + rows.len() as u64,
            message: format!("a profile needs at least two rows, found {}", rows.len()),
        });
    }
    Ok(Profile { quantity, rows })
}

/// Reads a profile file.
pub fn read_profile(path: impl AsRef<Path>) -> Result<Profile, TrialError> {
    let path = path.as_ref();
    parse_profile_bytes(&label(path), &read_bytes(path)?)
}

/// Profile text, checked to read back exactly (a state that is empty or has surrounding spaces does not).
pub fn profile_to_csv(profile: &Profile) -> Result<String, TrialError> {
    profile_csv_named(files::PROFILE_CSV, profile)
}

pub(crate) fn profile_csv_named(path: &str, profile: &Profile) -> Result<String, TrialError> {
    let with_state = profile.rows.iter().any(|r| r.state.is_some());
    let mut header = vec!["t_s", profile.quantity.column()];
    if with_state {
        header.push("state");
    }
    let mut out = Out::new(path, &header)?;
    for r in &profile.rows {
        let mut f = vec![num(r.t_s), num(r.value)];
        if with_state {
            f.push(r.state.clone().unwrap_or_default());
        }
        out.row(f)?;
    }
    let text = out.finish()?;
    let back = parse_profile(path, &text)?;
    same(path, &profile.rows, &back.rows)?;
    Ok(text)
}

/// Writes a profile file atomically.
pub fn write_profile(path: impl AsRef<Path>, profile: &Profile) -> Result<(), TrialError> {
    let path = path.as_ref();
    write_atomic(path, profile_csv_named(&label(path), profile)?.as_bytes())
}

// ---------------------------------------------------------------------------------------------------------
// row.csv

/// One row of `row.csv`: where one billet landed along the planted row.
#[derive(Clone, Debug, PartialEq)]
pub struct LandingRow {
    /// Landing position along the row, m.
    pub position_m: f64,
    /// Landing time, s on the trial's clock (optional column; never decreasing where given).
    pub t_s: Option<f64>,
    /// Bar that delivered the billet, `0..rake_bars_on_chain` (optional column).
    pub bar_index: Option<u32>,
}

const ROW_COLUMNS: [&str; 3] = ["position_m", "t_s", "bar_index"];

/// Parses `row.csv` text (`path` names it in errors); `bar_index`, where given, must be below
/// `rake_bars_on_chain`. Rows are kept in file order; positions are not required to increase (a billet may
/// roll past its predecessor), times are.
pub fn parse_row(path: &str, text: &str, rake_bars_on_chain: u32) -> Result<Vec<LandingRow>, TrialError> {
    parse_row_bytes(path, text.as_bytes(), rake_bars_on_chain)
}

pub(crate) fn parse_row_bytes(
    path: &str,
    bytes: &[u8],
    rake_bars_on_chain: u32,
) -> Result<Vec<LandingRow>, TrialError> {
    let table = Table::parse(path, bytes, &ROW_COLUMNS, &ROW_COLUMNS[..1])?;
    let mut order = TimeOrder::default();
    let mut rows = Vec::new();
    for c in table.rows() {
        let position_m = c.f64_req("position_m")?;
        let t_s = c.f64_opt("t_s")?;
        if let Some(t) = t_s {
            order.check(&c, "t_s", t)?;
        }
        let bar_index = match c.u32_opt("bar_index")? {
            Some(b) => Some(c.bar_check("bar_index", b, rake_bars_on_chain)?),
            None => None,
        };
        rows.push(LandingRow { position_m, t_s, bar_index });
    }
    Ok(rows)
}

/// Reads a `row.csv` file.
pub fn read_row(path: impl AsRef<Path>, rake_bars_on_chain: u32) -> Result<Vec<LandingRow>, TrialError> {
    let path = path.as_ref();
    parse_row_bytes(&label(path), &read_bytes(path)?, rake_bars_on_chain)
}

/// `row.csv` text for `rows`, checked to read back exactly.
pub fn row_to_csv(rows: &[LandingRow], rake_bars_on_chain: u32) -> Result<String, TrialError> {
    row_csv_named(files::ROW_CSV, rows, rake_bars_on_chain)
}

pub(crate) fn row_csv_named(path: &str, rows: &[LandingRow], rake_bars_on_chain: u32) -> Result<String, TrialError> {
    let with_t = rows.iter().any(|r| r.t_s.is_some());
    let with_bar = rows.iter().any(|r| r.bar_index.is_some());
    let mut header = vec!["position_m"];
    if with_t {
        header.push("t_s");
    }
    if with_bar {
        header.push("bar_index");
    }
    let mut out = Out::new(path, &header)?;
    for r in rows {
        let mut f = vec![num(r.position_m)];
        if with_t {
            f.push(opt_num(r.t_s));
        }
        if with_bar {
            f.push(opt_int(r.bar_index));
        }
        out.row(f)?;
    }
    let text = out.finish()?;
    same(path, rows, &parse_row(path, &text, rake_bars_on_chain)?)?;
    Ok(text)
}

/// Writes a `row.csv` file atomically.
pub fn write_row(path: impl AsRef<Path>, rows: &[LandingRow], rake_bars_on_chain: u32) -> Result<(), TrialError> {
    let path = path.as_ref();
    write_atomic(path, row_csv_named(&label(path), rows, rake_bars_on_chain)?.as_bytes())
}
