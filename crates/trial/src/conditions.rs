//! Condition tables: per-condition summaries of published or computed results.
//!
//! A condition table is a CSV file with the header `source,angle_deg,billets,rpm,sq,se,sm,bars,repeats`.
//! Writers write exactly that header; readers require all nine columns (in any order, like every CSV of this
//! project) and nothing else. `source` and `angle_deg` are required in every row; every other cell may be
//! empty (unknown, `None`). Rates are fractions in `0..=1`, never percent.

use crate::TrialError;
use crate::atomic::write_atomic;
use crate::error::CellProblem;
use crate::records::read_bytes;
use crate::table::{Out, Table, num, opt_int, opt_num, same};
use std::path::Path;

/// The header of a condition table, in the order writers use.
pub const CONDITION_COLUMNS: [&str; 9] = ["source", "angle_deg", "billets", "rpm", "sq", "se", "sm", "bars", "repeats"];

/// One condition of a condition table.
#[derive(Clone, Debug, PartialEq)]
pub struct ConditionRow {
    /// Where the numbers come from, e.g. `"wang2022_physical"`; required, non-empty.
    pub source: String,
    /// Chain inclination, degrees; required.
    pub angle_deg: f64,
    /// Billets loaded per run, count.
    pub billets: Option<u32>,
    /// Drive-wheel speed, rev/min.
    pub rpm: Option<f64>,
    /// Qualified filling rate Sq (bars carrying 1 or 2 billets / bars counted), fraction 0..=1.
    pub sq: Option<f64>,
    /// Miss rate Se (bars carrying no billet / bars counted), fraction 0..=1.
    pub se: Option<f64>,
    /// Multiple rate Sm (bars carrying 3 or more billets / bars counted), fraction 0..=1.
    pub sm: Option<f64>,
    /// Rake bars counted per run, count.
    pub bars: Option<u32>,
    /// Repeated runs averaged, count.
    pub repeats: Option<u32>,
}

/// Parses condition-table text (`path` names it in errors).
pub fn parse_conditions(path: &str, text: &str) -> Result<Vec<ConditionRow>, TrialError> {
    parse_conditions_bytes(path, text.as_bytes())
}

fn parse_conditions_bytes(path: &str, bytes: &[u8]) -> Result<Vec<ConditionRow>, TrialError> {
    let table = Table::parse(path, bytes, &CONDITION_COLUMNS, &CONDITION_COLUMNS)?;
    let mut rows = Vec::new();
    for c in table.rows() {
        let r = ConditionRow {
            source: c.str_req("source")?,
            angle_deg: c.f64_req("angle_deg")?,
            billets: c.u32_opt("billets")?,
            rpm: c.f64_opt("rpm")?,
            sq: c.rate_opt("sq")?,
            se: c.rate_opt("se")?,
            sm: c.rate_opt("sm")?,
            bars: c.u32_opt("bars")?,
            repeats: c.u32_opt("repeats")?,
        };
        let out = |column: &str, v: String, allowed| c.error(column, CellProblem::OutOfRange { text: v, allowed });
        if !(r.angle_deg > 0.0 && r.angle_deg < 180.0) {
            return Err(out("angle_deg", r.angle_deg.to_string(), "a chain angle in (0, 180) degrees"));
        }
        if let Some(v) = r.rpm.filter(|&v| v <= 0.0) {
            return Err(out("rpm", v.to_string(), "> 0 rev/min (no bar is counted on a chain at rest)"));
        }
        for (column, v) in [("billets", r.billets), ("bars", r.bars), ("repeats", r.repeats)] {
            if v == Some(0) {
                return Err(out(column, "0".into(), "at least 1 (leave the cell empty where unknown)"));
            }
        }
        if let (Some(q), Some(e), Some(m)) = (r.sq, r.se, r.sm)
            && (q + e + m - 1.0).abs() > 0.02
        {
            return Err(c.error("sm", CellProblem::RatesDoNotSum { sum: q + e + m }));
        }
        rows.push(r);
    }
    Ok(rows)
}

/// Reads a condition table.
pub fn read_conditions(path: impl AsRef<Path>) -> Result<Vec<ConditionRow>, TrialError> {
    let path = path.as_ref();
    parse_conditions_bytes(&path.display().to_string(), &read_bytes(path)?)
}

/// Condition-table text for `rows` (header [`CONDITION_COLUMNS`], empty cells for `None`), checked to read
/// back exactly: a rate outside `0..=1`, a non-finite number, or an empty `source` is an error.
pub fn conditions_to_csv(rows: &[ConditionRow]) -> Result<String, TrialError> {
    conditions_csv_named("conditions.csv", rows)
}

fn conditions_csv_named(path: &str, rows: &[ConditionRow]) -> Result<String, TrialError> {
    let mut out = Out::new(path, &CONDITION_COLUMNS)?;
    for r in rows {
        out.row([
            r.source.clone(),
            num(r.angle_deg),
            opt_int(r.billets),
            opt_num(r.rpm),
            opt_num(r.sq),
            opt_num(r.se),
            opt_num(r.sm),
            opt_int(r.bars),
            opt_int(r.repeats),
        ])?;
    }
    let text = out.finish()?;
    same(path, rows, &parse_conditions(path, &text)?)?;
    Ok(text)
}

/// Writes a condition table atomically.
pub fn write_conditions(path: impl AsRef<Path>, rows: &[ConditionRow]) -> Result<(), TrialError> {
    let path = path.as_ref();
    write_atomic(path, conditions_csv_named(&path.display().to_string(), rows)?.as_bytes())
}
