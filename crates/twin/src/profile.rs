//! Replayed speed profiles: a CSV of time and chain-wheel rpm or ground speed, with an optional machine
//! state, read with a column mapping (`shared/spec/drive.md`, "Replay of field-trial speed profiles").
//!
//! Field logs are irregular: rows go missing and the clock jumps. Between two samples closer than the gap
//! threshold the profile is interpolated linearly; across a longer interval (a gap) the last value is held
//! until the next sample, and the gap is reported. Times are shifted so that the first row is t = 0.

use std::fmt;
use std::path::Path;

/// How the time column is written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeFormat {
    /// Seconds as a number (`12.5`).
    Seconds,
    /// A calendar date and time, `YYYY-MM-DD HH:MM:SS[.fff]` (or with `T` between date and time), read as
    /// UTC-free local time: only differences matter.
    Datetime,
}

/// The unit of the speed column.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SpeedUnit {
    /// Chain drive-wheel speed, rev/min.
    Rpm,
    /// Ground speed, km/h.
    Kmh,
    /// Ground speed, m/s.
    Mps,
}

impl SpeedUnit {
    /// The unit as written in messages: `rpm`, `km/h`, `m/s`.
    pub fn label(self) -> &'static str {
        match self {
            Self::Rpm => "rpm",
            Self::Kmh => "km/h",
            Self::Mps => "m/s",
        }
    }

    /// Whether the profile gives ground speed (and so needs a ratio or a planting rate).
    pub fn is_ground_speed(self) -> bool {
        self != Self::Rpm
    }
}

/// Which columns of the file hold what. Defaults read a trial-format `profile.csv`: `t_s` in seconds and
/// whichever of `rpm`, `ground_speed_kmh`, `ground_speed_mps` the file has, with `state` if present.
#[derive(Clone, Debug, PartialEq)]
pub struct ColumnMap {
    /// Time column (default `t_s`).
    pub time_column: String,
    /// Its format (default `seconds`).
    pub time_format: TimeFormat,
    /// Speed column; empty (the default) picks `rpm`, `ground_speed_kmh` or `ground_speed_mps`, whichever
    /// the file has, with its unit.
    pub speed_column: String,
    /// Unit of `speed_column` (default `rpm`; ignored when the column is picked automatically).
    pub speed_unit: SpeedUnit,
    /// State column; empty (the default) uses `state` if the file has it, else every row is active.
    pub state_column: String,
    /// The state in which the meter runs (default `W`).
    pub active_state: String,
    /// An interval between samples longer than this is a gap, held rather than interpolated (s; default
    /// 0 = 1.5 × the median sampling interval).
    pub gap_s: f64,
}

impl Default for ColumnMap {
    fn default() -> Self {
        Self {
            time_column: "t_s".into(),
            time_format: TimeFormat::Seconds,
            speed_column: String::new(),
            speed_unit: SpeedUnit::Rpm,
            state_column: String::new(),
            active_state: "W".into(),
            gap_s: 0.0,
        }
    }
}

/// A problem reading a profile; it names the file, the line (header = 1) and the column.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// The file could not be read.
    #[error("{path}: cannot read: {cause}")]
    Io {
        /// The file.
        path: String,
        /// The cause (in the message, so not also the error's `source()`).
        cause: std::io::Error,
    },
    /// A bad header or cell.
    #[error("{path}:{line}: column `{column}`: {message}")]
    Cell {
        /// The file.
        path: String,
        /// Line number (header = 1).
        line: usize,
        /// The column.
        column: String,
        /// What is wrong.
        message: String,
    },
    /// A problem with the file as a whole.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// An interval of the log without samples, longer than the gap threshold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gap {
    /// Last sample before the gap (s, profile time).
    pub from_s: f64,
    /// First sample after it (s).
    pub to_s: f64,
}

impl Gap {
    /// Length of the gap (s).
    pub fn duration_s(&self) -> f64 {
        self.to_s - self.from_s
    }
}

/// One value of the profile at a time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProfileSample {
    /// Speed in the profile's unit.
    pub speed: f64,
    /// Whether the meter runs (the state is the active one).
    pub active: bool,
}

/// A speed profile ready to replay.
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedProfile {
    /// Where it came from.
    pub path: String,
    /// Unit of the speed values.
    pub unit: SpeedUnit,
    /// Sample times (s), from 0, strictly increasing.
    pub t_s: Vec<f64>,
    /// Speed at each sample, in `unit`.
    pub speed: Vec<f64>,
    /// Whether the meter runs at each sample.
    pub active: Vec<bool>,
    /// The state label of each sample, if the file has a state column.
    pub state: Option<Vec<String>>,
    /// The gap threshold used (s).
    pub gap_threshold_s: f64,
    /// The gaps.
    pub gaps: Vec<Gap>,
    /// Rows with the same time as the previous one (dropped: the first is kept).
    pub duplicate_times: usize,
}

impl fmt::Display for SpeedUnit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Rpm => "rpm",
            Self::Kmh => "km/h",
            Self::Mps => "m/s",
        })
    }
}

/// Seconds since 1970-01-01 of a civil date and time (proleptic Gregorian; H. Hinnant's days_from_civil).
fn civil_seconds(y: i64, m: i64, d: i64, hh: i64, mm: i64, ss: f64) -> f64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    (days * 86_400 + hh * 3600 + mm * 60) as f64 + ss
}

/// Parses `YYYY-MM-DD HH:MM:SS[.fff]` (or `T` for the space) to seconds since 1970.
pub fn parse_datetime(s: &str) -> Option<f64> {
    let s = s.trim();
    let (date, time) = s.split_once([' ', 'T'])?;
    let mut d = date.split('-');
    let (y, m, dd) = (d.next()?.parse::<i64>().ok()?, d.next()?.parse::<i64>().ok()?, d.next()?.parse::<i64>().ok()?);
    if d.next().is_some() || !(1..=12).contains(&m) || !(1..=31).contains(&dd) {
        return None;
    }
    let mut t = time.trim().split(':');
    let (hh, mm) = (t.next()?.parse::<i64>().ok()?, t.next()?.parse::<i64>().ok()?);
    let ss = t.next().map_or(Some(0.0), |x| x.parse::<f64>().ok())?;
    if t.next().is_some() || !(0..24).contains(&hh) || !(0..60).contains(&mm) || !(0.0..61.0).contains(&ss) {
        return None;
    }
    Some(civil_seconds(y, m, dd, hh, mm, ss))
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

impl SpeedProfile {
    /// Reads a profile file with a column mapping.
    pub fn read(path: &Path, map: &ColumnMap) -> Result<Self, ProfileError> {
        let p = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| ProfileError::Io { path: p.clone(), cause: source })?;
        Self::parse(&p, &bytes, map)
    }

    /// Parses profile text (`path` names it in errors).
    pub fn parse(path: &str, bytes: &[u8], map: &ColumnMap) -> Result<Self, ProfileError> {
        let file_err = |message: String| ProfileError::File { path: path.into(), message };
        let mut rdr = csv::ReaderBuilder::new().has_headers(true).trim(csv::Trim::All).from_reader(bytes);
        let headers: Vec<String> = rdr
            .headers()
            .map_err(|e| file_err(format!("cannot read the header: {e}")))?
            .iter()
            .map(str::to_string)
            .collect();
        let find = |name: &str| headers.iter().position(|h| h == name);
        let cell_err = |line: usize, column: &str, message: String| ProfileError::Cell {
            path: path.into(),
            line,
            column: column.into(),
            message,
        };
        let time_col = find(&map.time_column).ok_or_else(|| {
            cell_err(1, &map.time_column, format!("the time column is missing (header: {})", headers.join(",")))
        })?;
        let (speed_name, unit) = if map.speed_column.is_empty() {
            let found: Vec<(&str, SpeedUnit)> =
                [("rpm", SpeedUnit::Rpm), ("ground_speed_kmh", SpeedUnit::Kmh), ("ground_speed_mps", SpeedUnit::Mps)]
                    .into_iter()
                    .filter(|(n, _)| find(n).is_some())
                    .collect();
            match found.as_slice() {
                [one] => (one.0.to_string(), one.1),
                [] => {
                    return Err(file_err(
                        "no speed column: give one of rpm, ground_speed_kmh, ground_speed_mps, or name it \
                         (--speed-column, with --speed-unit)"
                            .into(),
                    ));
                }
                _ => {
                    return Err(file_err("more than one speed column: name the one to follow (--speed-column)".into()));
                }
            }
        } else {
            // A named column whose name says another unit than the one it is read in (a km/h log read
            // as rpm because no unit was given) would run the chain at the wrong speed without a word.
            let name = map.speed_column.to_ascii_lowercase();
            let says =
                [("kmh", SpeedUnit::Kmh), ("km_h", SpeedUnit::Kmh), ("mps", SpeedUnit::Mps), ("rpm", SpeedUnit::Rpm)]
                    .into_iter()
                    .find(|(suffix, _)| name.ends_with(suffix));
            if let Some((_, unit)) = says.filter(|(_, u)| *u != map.speed_unit) {
                return Err(cell_err(
                    1,
                    &map.speed_column,
                    format!(
                        "the column's name says {} but it would be read as {}: give its unit (--speed-unit, or \
                         [profile] speed_unit)",
                        unit.label(),
                        map.speed_unit.label()
                    ),
                ));
            }
            (map.speed_column.clone(), map.speed_unit)
        };
        let speed_col = find(&speed_name).ok_or_else(|| {
            cell_err(1, &speed_name, format!("the speed column is missing (header: {})", headers.join(",")))
        })?;
        let state_name = if map.state_column.is_empty() { "state".to_string() } else { map.state_column.clone() };
        let state_col = find(&state_name);
        if state_col.is_none() && !map.state_column.is_empty() {
            return Err(cell_err(1, &state_name, "the state column is missing".into()));
        }

        let (mut t_s, mut speed, mut active, mut states) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut duplicate_times = 0;
        let mut t0 = None;
        for (k, rec) in rdr.records().enumerate() {
            let line = k + 2;
            let rec = rec.map_err(|e| file_err(format!("line {line}: {e}")))?;
            let get = |c: usize| rec.get(c).unwrap_or("");
            let traw = get(time_col);
            let t_abs = match map.time_format {
                TimeFormat::Seconds => traw.parse::<f64>().ok().filter(|x| x.is_finite()),
                TimeFormat::Datetime => parse_datetime(traw),
            }
            .ok_or_else(|| {
                let want = match map.time_format {
                    TimeFormat::Seconds => "a number of seconds",
                    TimeFormat::Datetime => "a date and time YYYY-MM-DD HH:MM:SS",
                };
                cell_err(line, &map.time_column, format!("`{traw}` is not {want}"))
            })?;
            let t = t_abs - *t0.get_or_insert(t_abs);
            let sraw = get(speed_col);
            let v = sraw
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| cell_err(line, &speed_name, format!("`{sraw}` is not a number")))?;
            if v < 0.0 {
                return Err(cell_err(line, &speed_name, format!("speed {v} is negative")));
            }
            // The trial format's limits: one table for both readers.
            let (max, allowed) = match unit {
                SpeedUnit::Rpm => canetwin_trial::ProfileQuantity::Rpm,
                SpeedUnit::Kmh => canetwin_trial::ProfileQuantity::GroundSpeedKmh,
                SpeedUnit::Mps => canetwin_trial::ProfileQuantity::GroundSpeedMps,
            }
            .admitted();
            if v > max {
                return Err(cell_err(
                    line,
                    &speed_name,
                    format!("speed {v} {} is above {max:.1} (admitted: {allowed})", unit.label()),
                ));
            }
            if let Some(&last) = t_s.last() {
                if t < last {
                    return Err(cell_err(
                        line,
                        &map.time_column,
                        format!("time goes backwards ({t} s after {last} s)"),
                    ));
                }
                if t == last {
                    duplicate_times += 1;
                    continue;
                }
            }
            let state = state_col.map(|c| get(c).to_string());
            active.push(state.as_deref().is_none_or(|s| s == map.active_state));
            if let Some(s) = state {
                states.push(s);
            }
            t_s.push(t);
            speed.push(v);
        }
        if t_s.len() < 2 {
            return Err(file_err(format!("a profile needs at least two rows, found {}", t_s.len())));
        }
        let intervals: Vec<f64> = t_s.windows(2).map(|w| w[1] - w[0]).collect();
        let gap_threshold_s = if map.gap_s > 0.0 { map.gap_s } else { 1.5 * median(intervals.clone()) };
        let gaps = t_s
            .windows(2)
            .filter(|w| w[1] - w[0] > gap_threshold_s)
            .map(|w| Gap { from_s: w[0], to_s: w[1] })
            .collect();
        Ok(Self {
            path: path.into(),
            unit,
            t_s,
            speed,
            active,
            state: state_col.map(|_| states),
            gap_threshold_s,
            gaps,
            duplicate_times,
        })
    }

    /// Length of the profile (s).
    pub fn duration_s(&self) -> f64 {
        *self.t_s.last().expect("a profile has at least two rows")
    }

    /// The profile at time `t` (s): linear between samples, held across gaps, the first value before the
    /// start and the last after the end. The state is the one of the last sample at or before `t`.
    pub fn sample(&self, t: f64) -> ProfileSample {
        let n = self.t_s.len();
        let k = self.t_s.partition_point(|&x| x <= t);
        if k == 0 {
            return ProfileSample { speed: self.speed[0], active: self.active[0] };
        }
        let i = k - 1;
        if i + 1 >= n {
            return ProfileSample { speed: self.speed[n - 1], active: self.active[n - 1] };
        }
        let (ta, tb) = (self.t_s[i], self.t_s[i + 1]);
        let speed = if tb - ta > self.gap_threshold_s {
            self.speed[i]
        } else {
            self.speed[i] + (self.speed[i + 1] - self.speed[i]) * (t - ta) / (tb - ta)
        };
        ProfileSample { speed, active: self.active[i] }
    }

    /// Total time in gaps (s).
    pub fn gap_time_s(&self) -> f64 {
        self.gaps.iter().map(Gap::duration_s).sum()
    }

    /// Time in the active state (s), counting each interval by its starting sample.
    pub fn active_time_s(&self) -> f64 {
        self.t_s.windows(2).zip(&self.active).filter(|(_, a)| **a).map(|(w, _)| w[1] - w[0]).sum()
    }

    /// Number of working passes: runs of active samples.
    pub fn active_passes(&self) -> usize {
        let mut n = 0;
        let mut prev = false;
        for &a in &self.active {
            if a && !prev {
                n += 1;
            }
            prev = a;
        }
        n
    }

    /// Mean speed over the active samples, in the profile's unit (0 when none is active).
    pub fn active_mean_speed(&self) -> f64 {
        let v: Vec<f64> = self.speed.iter().zip(&self.active).filter(|(_, a)| **a).map(|(s, _)| *s).collect();
        if v.is_empty() { 0.0 } else { v.iter().sum::<f64>() / v.len() as f64 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_map() -> ColumnMap {
        ColumnMap {
            time_column: "timestamp".into(),
            time_format: TimeFormat::Datetime,
            speed_column: "wheel_speed_kmh".into(),
            speed_unit: SpeedUnit::Kmh,
            state_column: "state".into(),
            active_state: "W".into(),
            gap_s: 0.0,
        }
    }

    #[test]
    fn datetime_differences() {
        let a = parse_datetime("2023-10-23 06:50:50").unwrap();
        let b = parse_datetime("2023-10-23T10:07:24").unwrap();
        assert_eq!(b - a, 3.0 * 3600.0 + 16.0 * 60.0 + 34.0);
        // Across a month and a leap day.
        let c = parse_datetime("2024-02-28 23:59:59.5").unwrap();
        let d = parse_datetime("2024-03-01 00:00:00").unwrap();
        assert_eq!(d - c, 86_400.5);
        assert_eq!(parse_datetime("1970-01-01 00:00:00"), Some(0.0));
        for bad in ["2023-13-01 00:00:00", "2023-10-23", "2023-10-23 25:00:00", "x 1:2:3", "2023-10-23 06:50:50:1"] {
            assert_eq!(parse_datetime(bad), None, "{bad}");
        }
    }

    #[test]
    fn interpolates_and_holds_across_gaps() {
        let text = "t_s,rpm,state\n0,0,W\n1,10,W\n2,20,T\n6,60,W\n7,70,W\n";
        let p = SpeedProfile::parse("p.csv", text.as_bytes(), &ColumnMap::default()).unwrap();
        assert_eq!(p.unit, SpeedUnit::Rpm);
        assert_eq!(p.gap_threshold_s, 1.5);
        assert_eq!(p.gaps, vec![Gap { from_s: 2.0, to_s: 6.0 }]);
        assert_eq!(p.sample(0.5).speed, 5.0);
        assert_eq!(p.sample(4.0).speed, 20.0, "held across the gap");
        assert!(!p.sample(4.0).active);
        assert_eq!(p.sample(6.5).speed, 65.0);
        assert_eq!(p.sample(-1.0).speed, 0.0);
        assert_eq!(p.sample(100.0).speed, 70.0);
        assert_eq!(p.active_passes(), 2);
        assert_eq!(p.active_time_s(), 3.0);
    }

    #[test]
    fn errors_name_line_and_column() {
        let m = ColumnMap::default();
        let e = SpeedProfile::parse("p.csv", b"t_s,rpm\n0,1\n1,x\n", &m).unwrap_err().to_string();
        assert_eq!(e, "p.csv:3: column `rpm`: `x` is not a number");
        let e = SpeedProfile::parse("p.csv", b"t_s,rpm\n0,1\n-1,2\n", &m).unwrap_err().to_string();
        assert!(e.starts_with("p.csv:3: column `t_s`: time goes backwards"), "{e}");
        let e = SpeedProfile::parse("p.csv", b"time,rpm\n0,1\n", &m).unwrap_err().to_string();
        assert!(e.starts_with("p.csv:1: column `t_s`: the time column is missing"), "{e}");
        let e = SpeedProfile::parse("p.csv", b"t_s,speed\n0,1\n1,2\n", &m).unwrap_err().to_string();
        assert!(e.contains("no speed column"), "{e}");
        let e = SpeedProfile::parse("p.csv", b"t_s,rpm\n0,-1\n1,2\n", &m).unwrap_err().to_string();
        assert!(e.contains("negative"), "{e}");
        let e = SpeedProfile::parse("p.csv", b"t_s,rpm\n0,1\n", &m).unwrap_err().to_string();
        assert!(e.contains("at least two rows"), "{e}");
        let e = SpeedProfile::parse("p.csv", b"t_s,rpm\n0,1\n1,5000\n", &m).unwrap_err().to_string();
        assert!(e.starts_with("p.csv:3: column `rpm`: speed 5000 rpm is above 1000"), "{e}");
        // A km/h column named but read in the default rpm: refused, not run at 1/14 of the speed.
        let named = ColumnMap { speed_column: "wheel_speed_kmh".into(), ..ColumnMap::default() };
        let e = SpeedProfile::parse("p.csv", b"t_s,wheel_speed_kmh\n0,6\n1,6\n", &named).unwrap_err().to_string();
        assert!(e.contains("says km/h but it would be read as rpm"), "{e}");
        let named = ColumnMap { speed_unit: SpeedUnit::Kmh, ..named };
        assert!(SpeedProfile::parse("p.csv", b"t_s,wheel_speed_kmh\n0,6\n1,6\n", &named).is_ok());
        let dm = ColumnMap { time_format: TimeFormat::Datetime, ..ColumnMap::default() };
        let e = SpeedProfile::parse("p.csv", b"t_s,rpm\n2023-10-23 06:50:50,1\n12.0,2\n", &dm).unwrap_err().to_string();
        assert!(e.starts_with("p.csv:3: column `t_s`: `12.0` is not a date and time"), "{e}");
    }

    /// The real field log (`shared/data/field/`): 11,582 rows, 3 h 16 min 34 s, 213 missing rows, 2,483
    /// working rows in 91 passes (its README). The mean wheel speed over the working rows is 6.550 km/h
    /// (computed independently with Python's csv module); the README's "6.9 km/h" does not match the file.
    #[test]
    fn reads_the_field_log() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/field/tractor_ground_speed_1hz.csv");
        assert!(path.exists(), "{} is missing: the tests need ../shared beside the clone", path.display());
        let p = SpeedProfile::read(&path, &field_map()).unwrap();
        assert_eq!(p.t_s.len(), 11_582);
        assert_eq!(p.duration_s(), 3.0 * 3600.0 + 16.0 * 60.0 + 34.0);
        assert_eq!(p.unit, SpeedUnit::Kmh);
        let missing: f64 = p.gaps.iter().map(|g| g.duration_s() - 1.0).sum();
        assert_eq!(missing, 213.0, "the README's 213 missing rows are the gaps' missing seconds");
        assert_eq!(p.active.iter().filter(|a| **a).count(), 2_483);
        assert_eq!(p.active_passes(), 91);
        assert!((p.active_mean_speed() - 6.550_260).abs() < 1e-5, "{}", p.active_mean_speed());
    }
}
