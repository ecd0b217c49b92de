//! CSV readers: one test per error kind, each checking that the message names the file, the line and the
//! column; plus what readers accept.

use canetwin_trial::*;
use std::fs;
use tempfile::TempDir;

const TRIAL_TOML: &str = r#"format = "canetwin-trial/1"
kind = "measured"
description = "rig test, 117 deg, 200 billets"

[device]
chain_angle_deg = 117.0
rake_bars_on_chain = 10

[run]
setpoint_rpm = 90.0
"#;

const FILLS: &str = "t_s,bar_index,count\n4.0,0,1\n4.1,1,2\n";

/// A trial folder with `files` (name, text) over a valid trial.toml and fills.csv.
fn folder(files: &[(&str, &str)]) -> TempDir {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("trial.toml"), TRIAL_TOML).unwrap();
    fs::write(dir.path().join("fills.csv"), FILLS).unwrap();
    for (name, text) in files {
        fs::write(dir.path().join(name), text).unwrap();
    }
    dir
}

/// The error of reading a folder with `file` = `text`.
fn read_err(file: &str, text: &str) -> TrialError {
    let dir = folder(&[(file, text)]);
    Trial::read(dir.path()).expect_err("bad file was accepted")
}

/// Asserts that the message names `file`, `line` and `column`.
fn assert_located(e: &TrialError, file: &str, line: u64, column: &str) {
    let m = e.to_string();
    assert!(m.contains(&format!("{file}:{line}:")), "no `{file}:{line}:` in: {m}");
    assert!(m.contains(&format!("column `{column}`")), "no column `{column}` in: {m}");
}

#[test]
fn unknown_column() {
    let e = read_err("fills.csv", "t_s,bar_index,count,colour\n4.0,0,1,red\n");
    assert_located(&e, "fills.csv", 1, "colour");
    assert!(matches!(e, TrialError::Header { problem: HeaderProblem::Unknown { .. }, .. }), "{e:?}");
    let e = read_err("drive.csv", "t_s,setpoint_rpm,pressure_kpa\n0,90,1\n");
    assert_located(&e, "drive.csv", 1, "pressure_kpa");
}

#[test]
fn duplicate_column() {
    let e = read_err("hall.csv", "t_s,t_s\n1,1\n");
    assert_located(&e, "hall.csv", 1, "t_s");
    assert!(matches!(e, TrialError::Header { problem: HeaderProblem::Duplicate, .. }), "{e:?}");
}

#[test]
fn missing_required_column() {
    let e = read_err("fills.csv", "t_s,bar_index\n4.0,0\n");
    assert_located(&e, "fills.csv", 1, "count");
    assert!(matches!(e, TrialError::Header { problem: HeaderProblem::Missing, .. }), "{e:?}");
    let e = read_err("row.csv", "t_s,bar_index\n4.0,0\n");
    assert_located(&e, "row.csv", 1, "position_m");
}

#[test]
fn non_number() {
    let e = read_err("fills.csv", "t_s,bar_index,count\n4.0,0,1\n4.1,1,two\n");
    assert_located(&e, "fills.csv", 3, "count");
    assert!(matches!(&e, TrialError::Cell { problem: CellProblem::NotANumber { text }, .. } if text == "two"), "{e:?}");
    let e = read_err("drive.csv", "t_s,pressure_pa\n0,1e5\n0.1,high\n");
    assert_located(&e, "drive.csv", 3, "pressure_pa");
    let e = read_err("hall.csv", "t_s\n0.1\n0.2s\n");
    assert_located(&e, "hall.csv", 3, "t_s");
}

#[test]
fn non_finite_number() {
    let e = read_err("hall.csv", "t_s\n0.1\nNaN\n");
    assert_located(&e, "hall.csv", 3, "t_s");
    assert!(matches!(e, TrialError::Cell { problem: CellProblem::NotFinite { .. }, .. }), "{e:?}");
    let e = read_err("row.csv", "position_m\ninf\n");
    assert_located(&e, "row.csv", 2, "position_m");
}

#[test]
fn empty_required_cell() {
    let e = read_err("fills.csv", "t_s,bar_index,count\n4.0,0,1\n4.1,1,2\n,2,1\n");
    assert_located(&e, "fills.csv", 4, "t_s");
    assert!(matches!(e, TrialError::Cell { problem: CellProblem::Empty, .. }), "{e:?}");
    let e = read_err("profile.csv", "t_s,rpm,state\n0,90,W\n1,,W\n");
    assert_located(&e, "profile.csv", 3, "rpm");
}

#[test]
fn time_going_backwards() {
    let e = read_err("fills.csv", "t_s,bar_index,count\n4.0,0,1\n4.1,1,2\n4.05,2,1\n");
    assert_located(&e, "fills.csv", 4, "t_s");
    assert!(
        matches!(e, TrialError::Cell { problem: CellProblem::TimeBackwards { previous_line: 3, .. }, .. }),
        "{e:?}"
    );
    let e = read_err("hall.csv", "t_s\n0.2\n0.1\n");
    assert_located(&e, "hall.csv", 3, "t_s");
    let e = read_err("drive.csv", "t_s\n0\n1\n0.5\n");
    assert_located(&e, "drive.csv", 4, "t_s");
    let e = read_err("profile.csv", "t_s,ground_speed_mps\n0,1\n2,1\n1,1\n");
    assert_located(&e, "profile.csv", 4, "t_s");
    // row.csv: t_s is optional; empty cells are skipped, but the order holds across them.
    let e = read_err("row.csv", "position_m,t_s\n0.1,5\n0.2,\n0.3,4\n");
    assert_located(&e, "row.csv", 4, "t_s");
}

#[test]
fn bar_index_out_of_range() {
    let e = read_err("fills.csv", "t_s,bar_index,count\n4.0,10,1\n");
    assert_located(&e, "fills.csv", 2, "bar_index");
    assert!(
        matches!(
            e,
            TrialError::Cell { problem: CellProblem::BarOutOfRange { bar_index: 10, rake_bars_on_chain: 10 }, .. }
        ),
        "{e:?}"
    );
    let e = read_err("row.csv", "position_m,bar_index\n0.1,9\n0.2,12\n");
    assert_located(&e, "row.csv", 3, "bar_index");
}

#[test]
fn negative_count() {
    let e = read_err("fills.csv", "t_s,bar_index,count\n4.0,0,1\n4.1,1,-1\n");
    assert_located(&e, "fills.csv", 3, "count");
    assert!(matches!(e, TrialError::Cell { problem: CellProblem::Negative { .. }, .. }), "{e:?}");
    let e = read_err("fills.csv", "t_s,bar_index,count,box_remaining\n4.0,0,1,-3.0\n");
    assert_located(&e, "fills.csv", 2, "box_remaining");
    let e = read_err("fills.csv", "t_s,bar_index,count\n4.0,-1,1\n");
    assert_located(&e, "fills.csv", 2, "bar_index");
}

#[test]
fn fractional_and_huge_counts() {
    let e = read_err("fills.csv", "t_s,bar_index,count\n4.0,0,1.5\n");
    assert_located(&e, "fills.csv", 2, "count");
    assert!(matches!(e, TrialError::Cell { problem: CellProblem::NotWhole { .. }, .. }), "{e:?}");
    let e = read_err("fills.csv", "t_s,bar_index,count\n4.0,0,4294967296\n");
    assert_located(&e, "fills.csv", 2, "count");
    assert!(matches!(e, TrialError::Cell { problem: CellProblem::TooLarge { .. }, .. }), "{e:?}");
}

#[test]
fn profile_value_columns() {
    let e = read_err("profile.csv", "t_s,state\n0,W\n");
    assert!(matches!(e, TrialError::Header { problem: HeaderProblem::MissingOneOf, .. }), "{e:?}");
    let m = e.to_string();
    assert!(m.contains("profile.csv:1:") && m.contains("rpm") && m.contains("ground_speed_kmh"), "{m}");
    let e = read_err("profile.csv", "t_s,rpm,ground_speed_kmh\n0,90,6.5\n");
    assert_located(&e, "profile.csv", 1, "ground_speed_kmh");
    assert!(e.to_string().contains("`rpm`"), "{e}");
}

#[test]
fn profile_values_in_range_and_two_rows() {
    let e = read_err("profile.csv", "t_s,rpm\n0,90\n1,-5\n");
    assert_located(&e, "profile.csv", 3, "rpm");
    assert!(matches!(e, TrialError::Cell { problem: CellProblem::OutOfRange { .. }, .. }), "{e:?}");
    let e = read_err("profile.csv", "t_s,rpm\n0,90\n1,1e308\n");
    assert_located(&e, "profile.csv", 3, "rpm");
    let e = read_err("profile.csv", "t_s,ground_speed_kmh\n0,6\n1,150\n");
    assert!(e.to_string().contains("0 to 100 km/h"), "{e}");
    for text in ["t_s,rpm\n0,90\n", "t_s,rpm\n"] {
        let e = read_err("profile.csv", text);
        assert!(matches!(e, TrialError::Csv { .. }) && e.to_string().contains("at least two rows"), "{e:?}");
    }
}

#[test]
fn malformed_rows_are_located() {
    let e = read_err("fills.csv", "t_s,bar_index,count\n4.0,0,1\n4.1,1\n");
    assert!(matches!(e, TrialError::Csv { line: 3, .. }), "{e:?}");
    assert!(e.to_string().contains("fills.csv:3:"), "{e}");
    let e = read_err("hall.csv", "");
    assert!(matches!(e, TrialError::Csv { line: 1, .. }), "{e:?}");
    assert!(e.to_string().contains("hall.csv:1: no header"), "{e}");
    let e = read_err("drive.csv", "t_s,true_rpm\n0,1\n1,\u{0}\n");
    assert_located(&e, "drive.csv", 3, "true_rpm");
}

#[test]
fn invalid_utf8_is_located() {
    let dir = folder(&[]);
    fs::write(dir.path().join("hall.csv"), b"t_s\n0.5\n\xff\n").unwrap();
    let e = Trial::read(dir.path()).unwrap_err();
    assert!(e.to_string().contains("hall.csv:3:"), "{e}");
}

#[test]
fn the_first_error_is_reported() {
    let e = read_err("fills.csv", "t_s,bar_index,count\n4.0,0,x\n3.0,11,-1\n");
    assert_located(&e, "fills.csv", 2, "count");
}

#[test]
fn line_numbers_count_blank_lines_and_crlf() {
    let e = read_err("fills.csv", "t_s,bar_index,count\r\n4.0,0,1\r\n\r\n4.1,1,x\r\n");
    assert_located(&e, "fills.csv", 4, "count");
    let e = read_err("fills.csv", "t_s,bar_index,count\r\n4.0,x,1\r\n");
    assert_located(&e, "fills.csv", 2, "bar_index");
    let e = read_err("fills.csv", "t_s,bar_index,count\n\n\n4.0,0,1\n\n4.1,1,x\n");
    assert_located(&e, "fills.csv", 6, "count");
    // A quoted field spanning lines: the row is located where it starts.
    let e = read_err("profile.csv", "t_s,rpm,state\n0,90,\"two\nlines\"\n1,x,W\n");
    assert_located(&e, "profile.csv", 4, "rpm");
    let e = read_err("fills.csv", "t_s,bar_index,count\r\n4.0,0,1\r\n\r\n4.1,1\r\n");
    assert!(e.to_string().contains("fills.csv:4: row has 2 fields but the header has 3"), "{e}");
    let e = read_err("fills.csv", "\nt_s,bar_index,count\n4.0,0,1\n");
    assert!(e.to_string().contains("fills.csv:1: the header must be the first line"), "{e}");
}

#[test]
fn what_readers_accept() {
    // Any column order, spaces around cells, whole floats as counts, equal times, empty optional cells.
    let fills = parse_fills("f.csv", " count , t_s ,bar_index,box_remaining\n1, 4.0 ,0,3.0\n2,4.0,9,\n", 10).unwrap();
    assert_eq!(
        fills,
        [
            FillRow { t_s: 4.0, bar_index: 0, count: 1, chain_speed_mps: None, box_remaining: Some(3) },
            FillRow { t_s: 4.0, bar_index: 9, count: 2, chain_speed_mps: None, box_remaining: None },
        ]
    );
    let drive = parse_drive("d.csv", "true_rpm,t_s,valve_command\n,0,\n1.5,1,0.25\n").unwrap();
    assert_eq!(drive[0], DriveRow { t_s: 0.0, ..DriveRow::default() });
    assert_eq!(drive[1].true_rpm, Some(1.5));
    assert_eq!(drive[1].valve_command, Some(0.25));
    let p = parse_profile("p.csv", "ground_speed_mps,t_s\n1.5,0\n 1.5 ,2\n").unwrap();
    assert_eq!(p.quantity, ProfileQuantity::GroundSpeedMps);
    assert_eq!(
        p.rows,
        [ProfileRow { t_s: 0.0, value: 1.5, state: None }, ProfileRow { t_s: 2.0, value: 1.5, state: None }]
    );
    // A header-only file is an empty table.
    assert!(parse_hall("h.csv", "t_s\n").unwrap().is_empty());
}

#[test]
fn standalone_readers_and_writers() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("h.csv");
    let rows = vec![HallRow { t_s: 0.1 }, HallRow { t_s: 0.1 + 1e-15 }, HallRow { t_s: 1e300 }];
    write_hall(&p, &rows).unwrap();
    assert_eq!(read_hall(&p).unwrap(), rows);
    let e = read_fills(dir.path().join("none.csv"), 10).unwrap_err();
    assert!(matches!(e, TrialError::MissingFile { .. }), "{e:?}");
    assert!(e.to_string().contains("none.csv"), "{e}");
    let e = write_row(dir.path().join("r.csv"), &[LandingRow { position_m: 0.0, t_s: None, bar_index: Some(3) }], 3)
        .unwrap_err();
    assert!(e.to_string().contains("r.csv:2: column `bar_index`"), "{e}");
    assert!(!dir.path().join("r.csv").exists());
}
