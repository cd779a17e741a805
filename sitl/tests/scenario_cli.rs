//! `driftguard-sitl run` end to end: deterministic CSV bytes, and bad
//! scenario files refused with one line naming the field.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use driftguard_sitl::scenario::PAPER_TOML;
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_driftguard-sitl"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("driftguard-world-tests-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn run_to(out: &Path, seed: &str, extra: &[&str]) -> String {
    let o = bin()
        .args(["run", "--seed", seed, "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn same_seed_twice_gives_identical_csv_bytes() {
    let a = tmp("a.csv");
    let b = tmp("b.csv");
    let c = tmp("c.csv");
    let line_a = run_to(&a, "9", &[]);
    let line_b = run_to(&b, "9", &[]);
    run_to(&c, "10", &[]);
    let (a, b, c) = (
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        std::fs::read(&c).unwrap(),
    );
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_eq!(line_a, line_b);
    assert_eq!(line_a.lines().count(), 1, "{line_a}");
    assert!(line_a.starts_with("outcome=goal "), "{line_a}");
    let text = String::from_utf8(a).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("step,t_s,true_e_m"), "{header}");
    let cols = header.split(',').count();
    let rows: Vec<&str> = lines.collect();
    assert!(rows.len() > 250, "{} rows", rows.len());
    assert!(rows.iter().all(|r| r.split(',').count() == cols));
}

#[test]
fn no_avoidance_collides() {
    let out = tmp("straight.csv");
    let line = run_to(&out, "9", &["--no-avoidance"]);
    assert!(line.starts_with("outcome=collision "), "{line}");
}

fn refused(toml: &str, name: &str) -> String {
    let path = tmp(name);
    std::fs::write(&path, toml).unwrap();
    let o = bin()
        .args(["run", "--scenario"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(!o.status.success(), "{name} was accepted");
    let err = String::from_utf8(o.stderr).unwrap();
    assert_eq!(err.trim_end().lines().count(), 1, "{name}: {err}");
    err
}

#[test]
fn bad_scenarios_are_refused_naming_the_field() {
    let cases = [
        (
            "unknown.toml",
            PAPER_TOML.replacen("radius_m = 10.0", "radius_m = 10.0\nradius_ft = 3.0", 1),
            "unknown field `radius_ft`",
        ),
        (
            "negative.toml",
            PAPER_TOML.replacen("radius_m = 10.0", "radius_m = -10.0", 1),
            "obstacle.radius_m",
        ),
        (
            "goal_inside.toml",
            PAPER_TOML.replacen("radius_m = 10.0", "radius_m = 140.0", 1),
            "goal lies inside the obstacle",
        ),
        (
            "dt_zero.toml",
            PAPER_TOML.replacen("dt_s = 0.2", "dt_s = 0.0", 1),
            "dt_s: must be > 0",
        ),
        (
            "dt_negative.toml",
            PAPER_TOML.replacen("dt_s = 0.2", "dt_s = -0.2", 1),
            "dt_s: must be > 0",
        ),
        (
            "missing.toml",
            PAPER_TOML.replacen("cruise_speed_m_s = 5.0", "", 1),
            "missing field `cruise_speed_m_s`",
        ),
    ];
    for (name, toml, needle) in cases {
        assert_ne!(toml, PAPER_TOML, "{name}: edit did not apply");
        let err = refused(&toml, name);
        assert!(err.contains(needle), "{name}: {err}");
        assert!(
            err.contains(name),
            "{name}: message does not name the file: {err}"
        );
    }
}

#[test]
fn unknown_attack_is_refused() {
    let o = bin()
        .args(["run", "--attack", "teleport"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8(o.stderr).unwrap();
    assert!(err.contains("--attack") && err.contains("drift"), "{err}");
}

#[test]
fn pseudolites_fixture_flies_to_the_goal() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/scenarios/pseudolites.toml");
    let o = bin()
        .args(["run", "--seed", "4", "--scenario"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let line = String::from_utf8(o.stdout).unwrap();
    assert!(line.starts_with("outcome=goal "), "{line}");
}
