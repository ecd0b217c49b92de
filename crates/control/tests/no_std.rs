//! Keeps the library `#![no_std]` and allocation-free: checks the sources and the manifest on every test run.
//! (The same facts by hand: `cargo tree -p canetwin-control -e normal` lists only `libm`, and the crate builds
//! for a bare-metal target.) The unit tests under `src/tests/` are `#[cfg(test)]` and not checked here.

use std::fs;
use std::path::Path;

/// The code lines of a source, without comments.
fn code_lines(src: &str) -> impl Iterator<Item = &str> {
    src.lines().map(str::trim).filter(|l| !l.starts_with("//"))
}

#[test]
fn library_is_no_std() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let lib = fs::read_to_string(src.join("lib.rs")).unwrap();
    assert!(code_lines(&lib).any(|l| l == "#![no_std]"), "lib.rs lost #![no_std]");
    let mut checked = 0;
    for entry in fs::read_dir(&src).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "rs") {
            let text = fs::read_to_string(&path).unwrap();
            for line in code_lines(&text) {
                for banned in ["extern crate", "alloc::", "std::", "Vec<", "Box<", "String", "format!"] {
                    assert!(!line.contains(banned), "{}: `{banned}` in `{line}`", path.display());
                }
            }
            checked += 1;
        }
    }
    assert!(checked >= 4, "only {checked} sources found");
}

#[test]
fn only_libm_is_a_normal_dependency() {
    let manifest = include_str!("../Cargo.toml");
    let deps = manifest.split("\n[dependencies]").nth(1).expect("[dependencies]");
    let deps = deps.split("\n[").next().unwrap_or_default();
    let names: Vec<&str> = code_lines(deps)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| l.split(['=', '.', ' ']).next().unwrap_or_default())
        .collect();
    assert_eq!(names, ["libm"], "normal dependencies of canetwin-control");
}
