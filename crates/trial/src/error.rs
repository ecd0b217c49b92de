//! The error type of this crate: every variant names the file, and where it applies the line, the column and
//! the key or CSV column.

use std::fmt;

/// An error reading, validating or writing a trial folder, one of its files, or a condition table.
///
/// `Display` starts with `file:line` (and `:column` for TOML) so that editors and terminals can jump to it.
/// Lines are 1-based; in CSV files the header is line 1.
#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    /// A file could not be read, written, renamed or synced.
    #[error("{path}: cannot {action}: {cause}")]
    Io {
        /// File or folder.
        path: String,
        /// What was being done (`read`, `write`, `rename to`, ...).
        action: &'static str,
        /// Cause (in the message, so not also the error's `source()`: a chain printed it twice).
        cause: std::io::Error,
    },
    /// A required file (`trial.toml`, `fills.csv`, or the profile named in `[run] profile`) is absent.
    #[error("{path}: required file is missing")]
    MissingFile {
        /// The file that should exist.
        path: String,
    },
    /// trial.toml does not parse: syntax error, unknown key, wrong type, missing key, or an unknown `format`
    /// or `kind` value (the message from toml/serde names the offending key or value).
    #[error("{path}:{line}:{column}: {}{message}", key_prefix(key))]
    Toml {
        /// File.
        path: String,
        /// 1-based line.
        line: usize,
        /// 1-based column (in characters).
        column: usize,
        /// Dotted key (e.g. `device.chain_angle_deg`) when it could be located.
        key: Option<String>,
        /// What is wrong.
        message: String,
    },
    /// trial.toml parses but a value is not admissible (e.g. `rake_bars_on_chain = 0`).
    #[error("{path}:{line}:{column}: `{key}`: {message}")]
    InvalidMeta {
        /// File.
        path: String,
        /// 1-based line of the key (or of its table, or 1, when the key is absent).
        line: usize,
        /// 1-based column of the key.
        column: usize,
        /// Dotted key.
        key: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// A CSV file is malformed: no header, a row with a different number of fields than the header, bad
    /// quoting or invalid UTF-8.
    #[error("{path}:{line}: {message}")]
    Csv {
        /// File.
        path: String,
        /// 1-based line (the header is line 1).
        line: u64,
        /// What is wrong.
        message: String,
    },
    /// A problem with the header row (line 1) of a CSV file.
    #[error("{path}:1: column `{column}`: {problem}")]
    Header {
        /// File.
        path: String,
        /// Column name concerned (for [`HeaderProblem::MissingOneOf`], the alternatives).
        column: String,
        /// What is wrong.
        problem: HeaderProblem,
    },
    /// A problem with one cell of a CSV file.
    #[error("{path}:{line}: column `{column}`: {problem}")]
    Cell {
        /// File.
        path: String,
        /// 1-based line (the header is line 1, the first data row line 2).
        line: u64,
        /// Column name.
        column: String,
        /// What is wrong.
        problem: CellProblem,
    },
    /// The files of a trial contradict each other, or data given to a writer would not read back as given.
    #[error("{path}: {message}")]
    Inconsistent {
        /// File concerned.
        path: String,
        /// What is wrong.
        message: String,
    },
}

fn key_prefix(key: &Option<String>) -> String {
    key.as_ref().map(|k| format!("`{k}`: ")).unwrap_or_default()
}

/// What is wrong with a CSV header.
#[derive(Clone, Debug, PartialEq)]
pub enum HeaderProblem {
    /// The column is not one the file admits (a typo must not pass silently).
    Unknown {
        /// The columns the file admits.
        allowed: Vec<&'static str>,
    },
    /// The column appears more than once.
    Duplicate,
    /// A required column is absent.
    Missing,
    /// None of a set of alternative columns is present (`column` lists them).
    MissingOneOf,
    /// Two columns that exclude each other are both present.
    Conflicting {
        /// The other column.
        other: String,
    },
}

impl fmt::Display for HeaderProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Unknown { allowed } => write!(f, "unknown column (allowed: {})", allowed.join(", ")),
            Self::Duplicate => write!(f, "column appears more than once"),
            Self::Missing => write!(f, "required column is missing"),
            Self::MissingOneOf => write!(f, "exactly one of these columns is required, none is present"),
            Self::Conflicting { other } => write!(f, "excludes column `{other}`; give only one of them"),
        }
    }
}

/// What is wrong with a CSV cell.
#[derive(Clone, Debug, PartialEq)]
pub enum CellProblem {
    /// The cell of a required column is empty.
    Empty,
    /// The text is not a number.
    NotANumber {
        /// The cell's text.
        text: String,
    },
    /// The number is NaN or infinite.
    NotFinite {
        /// The cell's text.
        text: String,
    },
    /// A count or index that is not a whole number.
    NotWhole {
        /// The cell's text.
        text: String,
    },
    /// A count or index below zero.
    Negative {
        /// The cell's text.
        text: String,
    },
    /// A count or index above 4 294 967 295 (`u32::MAX`).
    TooLarge {
        /// The cell's text.
        text: String,
    },
    /// `t_s` is earlier than on the previous row (rows must be in time order; equal times are allowed).
    TimeBackwards {
        /// This row's time, s.
        t_s: f64,
        /// The previous row's time, s.
        previous_t_s: f64,
        /// 1-based line of the previous row.
        previous_line: u64,
    },
    /// `bar_index` is not in `0..rake_bars_on_chain`.
    BarOutOfRange {
        /// The index given.
        bar_index: u32,
        /// `[device] rake_bars_on_chain` of the trial.
        rake_bars_on_chain: u32,
    },
    /// A counted bar's `t_s` earlier than `[run] chain_start_s`: no bar is counted before the chain
    /// starts, so the two clocks disagree.
    BeforeChainStart {
        /// The row's time, s.
        t_s: f64,
        /// `[run] chain_start_s` of the trial, s.
        chain_start_s: f64,
    },
    /// A value outside what the column admits.
    OutOfRange {
        /// The cell's text.
        text: String,
        /// What is admitted.
        allowed: &'static str,
    },
    /// `sq`, `se` and `sm` all given but not summing to 1 (within 0.02, for rates rounded to whole
    /// percent).
    RatesDoNotSum {
        /// sq + se + sm.
        sum: f64,
    },
    /// A rate that is not a fraction in `0..=1`.
    RateOutOfRange {
        /// The value given.
        value: f64,
    },
}

impl fmt::Display for CellProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Empty => write!(f, "empty cell in a required column"),
            Self::NotANumber { text } => write!(f, "`{text}` is not a number"),
            Self::NotFinite { text } => write!(f, "`{text}` is not a finite number"),
            Self::NotWhole { text } => write!(f, "`{text}` is not a whole number"),
            Self::Negative { text } => write!(f, "`{text}` is negative; a count or index must be >= 0"),
            Self::TooLarge { text } => write!(f, "`{text}` is too large (at most {})", u32::MAX),
            Self::TimeBackwards { t_s, previous_t_s, previous_line } => write!(
                f,
                "time goes backwards: {t_s} s after {previous_t_s} s on line {previous_line} (rows must be in time order)"
            ),
            Self::BarOutOfRange { bar_index, rake_bars_on_chain } => write!(
                f,
                "bar index {bar_index} out of range: rake_bars_on_chain = {rake_bars_on_chain}, so 0..={}",
                rake_bars_on_chain.saturating_sub(1)
            ),
            Self::BeforeChainStart { t_s, chain_start_s } => write!(
                f,
                "a bar counted at {t_s} s, before the chain started ([run] chain_start_s = {chain_start_s} s): the files' clocks disagree"
            ),
            Self::OutOfRange { text, allowed } => write!(f, "`{text}` is out of range: {allowed}"),
            Self::RatesDoNotSum { sum } => {
                write!(f, "sq + se + sm = {sum}, not 1 (every counted bar has 0, 1–2 or 3+ billets)")
            }
            Self::RateOutOfRange { value } => {
                write!(f, "rate {value} is not a fraction in 0..=1 (rates are fractions, not percent)")
            }
        }
    }
}
