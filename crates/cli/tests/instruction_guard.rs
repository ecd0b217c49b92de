//! Performance regression guard by instruction count (the performance issue): callgrind counts the
//! instructions the shipped binary executes, which does not depend on the machine's speed or load and
//! repeats to within a few hundred instructions in billions. Each case is run twice with different
//! step counts; the difference divided by the extra sphere-steps is the cost of one sphere-step in the
//! timed phase, free of start-up, settling and output.
//!
//! The bounds sit 5 % above the values recorded with Rust 1.95 on this project's machine: a slowdown of
//! the kernel, the integration, the wall queries or the device's per-step work beyond that fails. An
//! improvement passes and prints the new figure (lower the record with it). A different compiler version
//! may move the counts by a few percent.
//!
//! Needs `valgrind` (Debian: `apt-get install valgrind`; `.ci/run` installs it) and fails, rather than
//! skips, without it. The binary is the release build for x86-64-v3 (`.cargo/config.toml`: AVX2, which
//! valgrind decodes; it cannot decode AVX-512, so never `target-cpu=native` here), which is what ships.
//! Records: 1,051 / 1,102 / 1,586 before the batched contact law and the x86-64-v3 build; 862 / 927
//! / 1,066 with the device's analytic cuboid rake bars and rectangle plates (1,225 with them as meshes
//! whose queries reject triangles by their plane, 1,288 without that); 848 / 915 / 1,053 with the
//! second sphere's pair shares in the transposed order (the force sums no longer test each pair); now
//! 872 / 859 / 999 with the first half-step's rotations four bodies at a time (more instructions for
//! plain spheres, whose one division chain is short, but 2 % less time on box600; fewer for clumps).
//! Since 2026-12-23: clump200 820, its lattice a bounding radius from the walls as the peer's (the same
//! code, a different state 2,000 steps in); box600 783, plain spheres' orientations no longer
//! integrated (`SimParams::sphere_orientation`). Then 716 / 755 / 938: the contact law's options as
//! constants of its compiled copies, its rare cases (rescaled, sliding, capped) out of the common
//! lane loop, the walls' contacts through the batched law, a plane's contact without a call.
//! Since 2026-12-24: 729 / 765 / 977, the second sphere's shares summed directly in phase B (a
//! read-modify-write of its sum per touching pair instead of a store, and phase C's zeroing of it),
//! which costs 2–4 % more instructions but spares the per-pair share array's memory traffic: 1.31× the
//! speed at 20,000 spheres, 1.05× at 600 (in one process, alternating blocks).

use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("canetwin-igard-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Instructions executed by `canetwin args…` under callgrind.
fn instructions(dir: &Path, tag: &str, args: &[&str]) -> u64 {
    let out_file = dir.join(format!("callgrind.{tag}"));
    let out = Command::new("valgrind")
        .arg("--tool=callgrind")
        .arg(format!("--callgrind-out-file={}", out_file.display()))
        .arg(env!("CARGO_BIN_EXE_canetwin"))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run valgrind ({e}): install it (Debian: apt-get install valgrind)"));
    assert!(out.status.success(), "callgrind run {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&out_file).unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix("summary:").or_else(|| l.strip_prefix("totals:")))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or_else(|| panic!("no instruction total in {}", out_file.display()))
}

/// Checks instructions per sphere-step against the recorded value (+5 %).
fn check(case: &str, per_sphere_step: f64, recorded: f64) {
    let ratio = per_sphere_step / recorded;
    println!("{case}: {per_sphere_step:.1} instructions per sphere-step (recorded {recorded:.1}, ratio {ratio:.3})");
    assert!(
        ratio <= 1.05,
        "{case}: {per_sphere_step:.1} instructions per sphere-step, {:.1} % above the recorded {recorded:.1}: a \
         slowdown. Profile with `valgrind --tool=callgrind` and `callgrind_annotate`.",
        100.0 * (ratio - 1.0)
    );
}

/// A `canetwin bench` case: settle 2,000 steps, then 1,000 or 3,000 timed steps of 600 spheres.
fn bench_case(case: &str, recorded: f64) {
    let dir = tmp(case);
    let run = |steps: &str| {
        let args = ["bench", "--case", case, "--threads", "1", "--settle", "2000", "--steps", steps];
        instructions(&dir, steps, &args)
    };
    let (a, b) = (run("1000"), run("3000"));
    check(case, (b - a) as f64 / (2_000.0 * 600.0), recorded);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn box600_instructions_per_sphere_step_stay_bounded() {
    bench_case("box600", 729.0);
}

#[test]
fn clump200_instructions_per_sphere_step_stay_bounded() {
    bench_case("clump200", 765.0);
}

/// The whole seed-filling device (meshed rake bars on the moving chain, box planes, counter): 120 billets
/// generated at 200/s, the chain started at 1 s, runs to 1.1 s and to 1.3 s (the extra 5,000 steps of
/// 40 µs with the chain running through the full box).
#[test]
fn fill_instructions_per_sphere_step_stay_bounded() {
    let dir = tmp("fill");
    let config = dir.join("guard.toml");
    std::fs::write(&config, "[chain]\nstart_s = 1.0\n[billets]\ncount = 120\nrate_per_s = 200.0\n").unwrap();
    let run = |end: &str| {
        let out = dir.join(format!("out{end}"));
        let args = [
            "fill",
            "--config",
            config.to_str().unwrap(),
            "--end-time",
            end,
            "--threads",
            "1",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ];
        instructions(&dir, end, &args)
    };
    let (a, b) = (run("1.1"), run("1.3"));
    let summary = |end: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join(format!("out{end}/summary.json"))).unwrap()).unwrap()
    };
    let (sa, sb) = (summary("1.1"), summary("1.3"));
    assert_eq!(sb["billets_generated"], 120, "the guard case changed: {sb}");
    assert_eq!(sb["billets_thrown"], 0, "the guard case changed: {sb}");
    // About 5,000 steps of 40 µs (20 % of the Rayleigh time) with 360 spheres.
    let steps = sb["steps"].as_u64().unwrap() - sa["steps"].as_u64().unwrap();
    check("fill (chain running)", (b - a) as f64 / (steps as f64 * 360.0), 977.0);
    let _ = std::fs::remove_dir_all(&dir);
}
