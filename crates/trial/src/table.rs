//! Internal CSV machinery shared by every file reader and writer: header checks, typed cells with located
//! errors, time-order checks, and writing with full `f64` precision.

use crate::error::{CellProblem, HeaderProblem, TrialError};

/// A parsed CSV file whose header has been checked against the columns the file admits.
pub(crate) struct Table {
    path: String,
    /// Canonical column name at each position.
    header: Vec<&'static str>,
    rows: Vec<(u64, csv::StringRecord)>,
}

/// One data row of a [`Table`], with typed, located accessors.
pub(crate) struct Cells<'a> {
    table: &'a Table,
    line: u64,
    record: &'a csv::StringRecord,
}

/// 1-based line of the record whose parse began at byte `start` of `bytes`. (The csv crate's own line
/// numbers skip blank lines and are off by one after CRLF; its byte offset can point at the terminator
/// before the record or at blank lines, which are skipped here.)
fn line_at(bytes: &[u8], start: u64) -> u64 {
    let mut i = usize::try_from(start).unwrap_or(usize::MAX).min(bytes.len());
    while i < bytes.len() && (bytes[i] == b'\n' || bytes[i] == b'\r') {
        i += 1;
    }
    1 + bytes[..i].iter().filter(|&&c| c == b'\n').count() as u64
}

fn csv_error(path: &str, bytes: &[u8], e: &csv::Error) -> TrialError {
    let line = e.position().map(|p| line_at(bytes, p.byte())).unwrap_or(1);
    let message = match e.kind() {
        csv::ErrorKind::UnequalLengths { expected_len, len, .. } => {
            format!("row has {len} fields but the header has {expected_len}")
        }
        csv::ErrorKind::Utf8 { err, .. } => format!("invalid UTF-8 in field {}", err.field() + 1),
        _ => e.to_string(),
    };
    TrialError::Csv { path: path.into(), line, message }
}

impl Table {
    /// Parses `bytes` (named `path` in errors). Every header column must be in `allowed`, appear once, and
    /// every column of `required` must be present. Reading stops at the first malformed row.
    pub(crate) fn parse(
        path: &str,
        bytes: &[u8],
        allowed: &[&'static str],
        required: &[&'static str],
    ) -> Result<Self, TrialError> {
        if bytes.first().is_some_and(|&c| c == b'\n' || c == b'\r') {
            return Err(TrialError::Csv {
                path: path.into(),
                line: 1,
                message: "the header must be the first line (found an empty line)".into(),
            });
        }
        let mut rdr = csv::ReaderBuilder::new().trim(csv::Trim::All).has_headers(true).from_reader(bytes);
        let raw = rdr.headers().map_err(|e| csv_error(path, bytes, &e))?.clone();
        if raw.is_empty() {
            return Err(TrialError::Csv {
                path: path.into(),
                line: 1,
                message: "no header row (the file is empty)".into(),
            });
        }
        let mut header = Vec::with_capacity(raw.len());
        for name in raw.iter() {
            let Some(&canon) = allowed.iter().find(|&&a| a == name) else {
                return Err(TrialError::Header {
                    path: path.into(),
                    column: name.into(),
                    problem: HeaderProblem::Unknown { allowed: allowed.to_vec() },
                });
            };
            if header.contains(&canon) {
                return Err(TrialError::Header {
                    path: path.into(),
                    column: name.into(),
                    problem: HeaderProblem::Duplicate,
                });
            }
            header.push(canon);
        }
        for &r in required {
            if !header.contains(&r) {
                return Err(TrialError::Header {
                    path: path.into(),
                    column: r.into(),
                    problem: HeaderProblem::Missing,
                });
            }
        }
        let mut rows = Vec::new();
        // Line numbers as `line_at` gives them, counted on from the previous row (counting from the start of
        // the file for every row would be quadratic).
        let (mut at, mut line) = (0usize, 1u64);
        for rec in rdr.records() {
            let rec = rec.map_err(|e| csv_error(path, bytes, &e))?;
            let mut i = rec.position().map_or(at, |p| usize::try_from(p.byte()).unwrap_or(usize::MAX)).min(bytes.len());
            while i < bytes.len() && (bytes[i] == b'\n' || bytes[i] == b'\r') {
                i += 1;
            }
            if i >= at {
                line += bytes[at..i].iter().filter(|&&c| c == b'\n').count() as u64;
                at = i;
            }
            rows.push((line, rec));
        }
        Ok(Self { path: path.into(), header, rows })
    }

    /// File name used in errors.
    pub(crate) fn path(&self) -> &str {
        &self.path
    }

    /// Whether the header has `column`.
    pub(crate) fn has(&self, column: &str) -> bool {
        self.header.contains(&column)
    }

    /// The data rows in file order.
    pub(crate) fn rows(&self) -> impl Iterator<Item = Cells<'_>> {
        self.rows.iter().map(move |(line, record)| Cells { table: self, line: *line, record })
    }
}

/// Parses a finite `f64`.
fn parse_f64(text: &str) -> Result<f64, CellProblem> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        Ok(_) => Err(CellProblem::NotFinite { text: text.into() }),
        Err(_) => Err(CellProblem::NotANumber { text: text.into() }),
    }
}

/// Parses a count or index: an integer, or a float with no fractional part (as spreadsheets write them).
fn parse_u32(text: &str) -> Result<u32, CellProblem> {
    if let Ok(i) = text.parse::<i64>() {
        return if i < 0 {
            Err(CellProblem::Negative { text: text.into() })
        } else {
            u32::try_from(i).map_err(|_| CellProblem::TooLarge { text: text.into() })
        };
    }
    let x = parse_f64(text)?;
    if x < 0.0 {
        Err(CellProblem::Negative { text: text.into() })
    } else if x.fract() != 0.0 {
        Err(CellProblem::NotWhole { text: text.into() })
    } else if x > f64::from(u32::MAX) {
        Err(CellProblem::TooLarge { text: text.into() })
    } else {
        // Whole and in 0..=u32::MAX, so the conversion is exact.
        Ok(x as u32)
    }
}

impl Cells<'_> {
    /// 1-based line of the row.
    pub(crate) fn line(&self) -> u64 {
        self.line
    }

    /// A located cell error.
    pub(crate) fn error(&self, column: &str, problem: CellProblem) -> TrialError {
        TrialError::Cell { path: self.table.path.clone(), line: self.line, column: column.into(), problem }
    }

    /// The cell's trimmed text; `None` when the file has no such column.
    fn raw(&self, column: &str) -> Option<&str> {
        let i = self.table.header.iter().position(|&c| c == column)?;
        Some(self.record.get(i).unwrap_or(""))
    }

    fn req<T>(&self, column: &str, parse: impl Fn(&str) -> Result<T, CellProblem>) -> Result<T, TrialError> {
        match self.raw(column) {
            None => Err(TrialError::Header {
                path: self.table.path.clone(),
                column: column.into(),
                problem: HeaderProblem::Missing,
            }),
            Some("") => Err(self.error(column, CellProblem::Empty)),
            Some(t) => parse(t).map_err(|p| self.error(column, p)),
        }
    }

    fn opt<T>(&self, column: &str, parse: impl Fn(&str) -> Result<T, CellProblem>) -> Result<Option<T>, TrialError> {
        match self.raw(column) {
            None | Some("") => Ok(None),
            Some(t) => parse(t).map(Some).map_err(|p| self.error(column, p)),
        }
    }

    /// A finite number from a required column.
    pub(crate) fn f64_req(&self, column: &str) -> Result<f64, TrialError> {
        self.req(column, parse_f64)
    }

    /// A finite number from an optional column; an empty cell or an absent column is `None`.
    pub(crate) fn f64_opt(&self, column: &str) -> Result<Option<f64>, TrialError> {
        self.opt(column, parse_f64)
    }

    /// A count or index from a required column.
    pub(crate) fn u32_req(&self, column: &str) -> Result<u32, TrialError> {
        self.req(column, parse_u32)
    }

    /// A count or index from an optional column.
    pub(crate) fn u32_opt(&self, column: &str) -> Result<Option<u32>, TrialError> {
        self.opt(column, parse_u32)
    }

    /// Text from a required column.
    pub(crate) fn str_req(&self, column: &str) -> Result<String, TrialError> {
        self.req(column, |t| Ok(t.to_string()))
    }

    /// Text from an optional column; an empty cell is `None`.
    pub(crate) fn str_opt(&self, column: &str) -> Result<Option<String>, TrialError> {
        self.opt(column, |t| Ok(t.to_string()))
    }

    /// A bar index checked against `rake_bars_on_chain`.
    pub(crate) fn bar_check(&self, column: &str, bar_index: u32, rake_bars_on_chain: u32) -> Result<u32, TrialError> {
        if bar_index < rake_bars_on_chain {
            Ok(bar_index)
        } else {
            Err(self.error(column, CellProblem::BarOutOfRange { bar_index, rake_bars_on_chain }))
        }
    }

    /// A rate checked to be a fraction in `0..=1`.
    pub(crate) fn rate_opt(&self, column: &str) -> Result<Option<f64>, TrialError> {
        let v = self.f64_opt(column)?;
        match v {
            Some(x) if !(0.0..=1.0).contains(&x) => Err(self.error(column, CellProblem::RateOutOfRange { value: x })),
            _ => Ok(v),
        }
    }
}

/// Checks that times never decrease from row to row.
#[derive(Default)]
pub(crate) struct TimeOrder {
    prev: Option<(f64, u64)>,
}

impl TimeOrder {
    /// Records `t_s` of `cells`' row, or fails if it is earlier than the previous row's.
    pub(crate) fn check(&mut self, cells: &Cells<'_>, column: &str, t_s: f64) -> Result<(), TrialError> {
        if let Some((previous_t_s, previous_line)) = self.prev
            && t_s < previous_t_s
        {
            return Err(cells.error(column, CellProblem::TimeBackwards { t_s, previous_t_s, previous_line }));
        }
        self.prev = Some((t_s, cells.line()));
        Ok(())
    }
}

/// Builds CSV text; numbers are written with `f64`'s `Display`, which round-trips exactly.
pub(crate) struct Out {
    path: String,
    w: csv::Writer<Vec<u8>>,
}

impl Out {
    /// Starts a file (named `path` in errors) with its header.
    pub(crate) fn new(path: &str, header: &[&str]) -> Result<Self, TrialError> {
        let w = csv::WriterBuilder::new().terminator(csv::Terminator::Any(b'\n')).from_writer(Vec::new());
        let mut out = Self { path: path.into(), w };
        out.row(header.iter().map(|s| s.to_string()))?;
        Ok(out)
    }

    /// Appends one row.
    pub(crate) fn row(&mut self, fields: impl IntoIterator<Item = String>) -> Result<(), TrialError> {
        let fields: Vec<String> = fields.into_iter().collect();
        self.w.write_record(&fields).map_err(|e| self.fail(e))
    }

    fn fail(&self, e: impl std::fmt::Display) -> TrialError {
        TrialError::Inconsistent { path: self.path.clone(), message: format!("cannot format CSV: {e}") }
    }

    /// The complete text.
    pub(crate) fn finish(self) -> Result<String, TrialError> {
        let path = self.path;
        let bytes = self
            .w
            .into_inner()
            .map_err(|e| TrialError::Inconsistent { path: path.clone(), message: format!("cannot format CSV: {e}") })?;
        String::from_utf8(bytes)
            .map_err(|e| TrialError::Inconsistent { path, message: format!("cannot format CSV: {e}") })
    }
}

/// A number as written to CSV.
pub(crate) fn num(x: f64) -> String {
    format!("{x}")
}

/// An optional number as written to CSV: empty for `None`.
pub(crate) fn opt_num(x: Option<f64>) -> String {
    x.map(num).unwrap_or_default()
}

/// An optional integer as written to CSV: empty for `None`.
pub(crate) fn opt_int(x: Option<u32>) -> String {
    x.map(|v| v.to_string()).unwrap_or_default()
}

/// Fails unless `reread` equals `given`: a writer never writes what its reader would read differently.
pub(crate) fn same<T: PartialEq + std::fmt::Debug>(path: &str, given: &[T], reread: &[T]) -> Result<(), TrialError> {
    if let Some((i, (g, r))) = given.iter().zip(reread).enumerate().find(|(_, (g, r))| g != r) {
        return Err(TrialError::Inconsistent {
            path: path.into(),
            message: format!(
                "row {} (line {}) would read back as {r:?}, not as given {g:?} (e.g. text with surrounding \
                 spaces, or an empty text, which reads as absent)",
                i + 1,
                i + 2
            ),
        });
    }
    if given.len() != reread.len() {
        return Err(TrialError::Inconsistent {
            path: path.into(),
            message: format!("{} rows would read back as {}", given.len(), reread.len()),
        });
    }
    Ok(())
}
