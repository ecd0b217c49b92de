//! Condition tables: round trip and errors.

use canetwin_trial::reference::wang2022_conditions;
use canetwin_trial::*;
use std::fs;

const HEADER: &str = "source,angle_deg,billets,rpm,sq,se,sm,bars,repeats";

fn rows() -> Vec<ConditionRow> {
    vec![
        ConditionRow {
            source: "twin, run A".into(),
            angle_deg: 117.0,
            billets: Some(200),
            rpm: Some(90.0),
            sq: Some(0.87),
            se: Some(0.08),
            sm: Some(0.05),
            bars: Some(284),
            repeats: Some(3),
        },
        ConditionRow {
            source: "x".into(),
            angle_deg: 97.5,
            billets: None,
            rpm: None,
            sq: Some(1.0 / 3.0),
            se: Some(0.0),
            sm: Some(2.0 / 3.0),
            bars: None,
            repeats: None,
        },
    ]
}

fn assert_located(e: &TrialError, file: &str, line: u64, column: &str) {
    let m = e.to_string();
    assert!(m.contains(&format!("{file}:{line}:")), "no `{file}:{line}:` in: {m}");
    assert!(m.contains(&format!("column `{column}`")), "no column `{column}` in: {m}");
}

#[test]
fn round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.csv");
    write_conditions(&p, &rows()).unwrap();
    let text = fs::read_to_string(&p).unwrap();
    assert_eq!(text.lines().next(), Some(HEADER));
    assert_eq!(text.lines().nth(2), Some("x,97.5,,,0.3333333333333333,0,0.6666666666666666,,"));
    assert_eq!(read_conditions(&p).unwrap(), rows());
    assert_eq!(conditions_to_csv(&rows()).unwrap(), text);
}

#[test]
fn wang2022_table_round_trips() {
    let t = wang2022_conditions();
    let text = conditions_to_csv(&t).unwrap();
    assert_eq!(parse_conditions("w.csv", &text).unwrap(), t);
    assert_eq!(text.lines().nth(1), Some("wang2022_physical,97,200,90,0.4352,,,,3"));
}

#[test]
fn columns_in_any_order_and_empty_cells() {
    let t = "repeats,bars,sm,se,sq,rpm,billets,angle_deg,source\n,,,,0.5,,,117,paper\n";
    let r = parse_conditions("c.csv", t).unwrap();
    assert_eq!(
        r,
        [ConditionRow {
            source: "paper".into(),
            angle_deg: 117.0,
            billets: None,
            rpm: None,
            sq: Some(0.5),
            se: None,
            sm: None,
            bars: None,
            repeats: None
        }]
    );
}

#[test]
fn rate_out_of_range() {
    let e =
        parse_conditions("c.csv", &format!("{HEADER}\np,117,200,90,0.5,,,,3\np,117,200,90,76.4,,,,3\n")).unwrap_err();
    assert_located(&e, "c.csv", 3, "sq");
    assert!(matches!(e, TrialError::Cell { problem: CellProblem::RateOutOfRange { .. }, .. }), "{e:?}");
    assert!(e.to_string().contains("not percent"), "{e}");
    let e = parse_conditions("c.csv", &format!("{HEADER}\np,117,200,90,0.5,-0.01,,,3\n")).unwrap_err();
    assert_located(&e, "c.csv", 2, "se");
    let e = parse_conditions("c.csv", &format!("{HEADER}\np,117,200,90,0.5,0,1.5,,3\n")).unwrap_err();
    assert_located(&e, "c.csv", 2, "sm");
}

/// Values a count of rake bars cannot have: an angle no chain runs at, a chain at rest, zero billets, bars
/// or repeats behind a rate, and rates of one set of bars that do not add up to 1.
#[test]
fn inadmissible_values() {
    let cases = [
        ("p,200,200,90,0.5,,,,3", "angle_deg"),
        ("p,nan,200,90,0.5,,,,3", "angle_deg"),
        ("p,117,200,0,0.5,,,,3", "rpm"),
        ("p,117,0,90,0.5,,,,3", "billets"),
        ("p,117,200,90,0.5,,,0,3", "bars"),
        ("p,117,200,90,0.5,,,,0", "repeats"),
        ("p,117,200,90,0.5,0.5,0.5,,3", "sm"),
    ];
    for (row, column) in cases {
        let e = parse_conditions("c.csv", &format!("{HEADER}\np,117,200,90,0.5,,,,3\n{row}\n")).unwrap_err();
        assert_located(&e, "c.csv", 3, column);
    }
    // Rates rounded to whole percent still add up.
    assert!(parse_conditions("c.csv", &format!("{HEADER}\np,117,200,90,0.33,0.33,0.33,,3\n")).is_ok());
}

#[test]
fn header_errors() {
    let e = parse_conditions("c.csv", "source,angle_deg,billets,rpm,sq,se,sm,bars\np,117,,,,,,\n").unwrap_err();
    assert_located(&e, "c.csv", 1, "repeats");
    let e = parse_conditions("c.csv", &format!("{HEADER},notes\np,117,,,,,,,,x\n")).unwrap_err();
    assert_located(&e, "c.csv", 1, "notes");
}

#[test]
fn cell_errors() {
    let e = parse_conditions("c.csv", &format!("{HEADER}\n,117,,,,,,,\n")).unwrap_err();
    assert_located(&e, "c.csv", 2, "source");
    let e = parse_conditions("c.csv", &format!("{HEADER}\np,,,,,,,,\n")).unwrap_err();
    assert_located(&e, "c.csv", 2, "angle_deg");
    let e = parse_conditions("c.csv", &format!("{HEADER}\np,117,many,,,,,,\n")).unwrap_err();
    assert_located(&e, "c.csv", 2, "billets");
    let e = parse_conditions("c.csv", &format!("{HEADER}\np,117,,fast,,,,,\n")).unwrap_err();
    assert_located(&e, "c.csv", 2, "rpm");
    let e = parse_conditions("c.csv", &format!("{HEADER}\np,117,,,,,,-4,\n")).unwrap_err();
    assert_located(&e, "c.csv", 2, "bars");
}

#[test]
fn file_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("paper.csv");
    let e = read_conditions(&p).unwrap_err();
    assert!(matches!(e, TrialError::MissingFile { .. }) && e.to_string().contains("paper.csv"), "{e:?}");
    fs::write(&p, format!("{HEADER}\np,117,,,,,,,2.5\n")).unwrap();
    let e = read_conditions(&p).unwrap_err();
    assert_located(&e, "paper.csv", 2, "repeats");
}

#[test]
fn writer_refuses_what_would_not_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.csv");
    let mut r = rows();
    r[1].sq = Some(43.52);
    let e = write_conditions(&p, &r).unwrap_err();
    assert_located(&e, "c.csv", 3, "sq");
    let mut r = rows();
    r[0].source = String::new();
    let e = write_conditions(&p, &r).unwrap_err();
    assert_located(&e, "c.csv", 2, "source");
    let mut r = rows();
    r[0].rpm = Some(f64::INFINITY);
    assert!(write_conditions(&p, &r).is_err());
    assert!(!p.exists());
}
