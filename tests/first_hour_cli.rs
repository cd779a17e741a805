//! The first hour of a new user (issue 12): bad connection strings refused in one line
//! before any start-up log, `eval --help` marking `--out` required, no colour escapes in
//! a pipe, and `rehearse`'s table explaining itself.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{driftguard, output};

#[test]
fn a_bad_connect_is_refused_in_one_line_before_any_log() {
    for (addr, want) in [
        ("udpin:0.0.0.0", "no port"),
        ("udpin:0.0.0.0:99999", "out of range"),
        ("serial:/dev/ttyS0:abc", "baud rate"),
        ("127.0.0.1:14550", "udpin:127.0.0.1:14550"),
    ] {
        let out = output(driftguard().args(["monitor", "--connect", addr]));
        assert!(!out.ok, "{addr}");
        let lines: Vec<&str> = out
            .stderr
            .lines()
            .filter(|l| !l.trim().is_empty())
            .collect();
        assert_eq!(lines.len(), 1, "{addr}: {}", out.stderr);
        assert!(
            lines[0].starts_with("driftguard: error: connect: "),
            "{}",
            lines[0]
        );
        assert!(lines[0].contains(want), "{addr}: {}", lines[0]);
    }
}

#[test]
fn eval_help_marks_out_required_and_merge_still_parses() {
    let out = output(driftguard().args(["eval", "--help"]));
    assert!(out.ok, "{}", out.stderr);
    let usage = out
        .stdout
        .lines()
        .find(|l| l.starts_with("Usage:"))
        .unwrap();
    assert!(
        usage.contains("--out <DIR>") && !usage.contains("[--out"),
        "{usage}"
    );
    let out = output(driftguard().args(["eval", "--episodes", "1"]));
    assert!(!out.ok);
    assert!(out.stderr.contains("--out <DIR>"), "{}", out.stderr);
    // `merge` takes its own --out: the run's required --out does not apply.
    let out = output(driftguard().args(["eval", "merge", "--help"]));
    assert!(out.ok, "{}", out.stderr);
}

#[test]
fn no_colour_escapes_in_a_pipe() {
    let dir = common::TempDir::new("first-hour-colour");
    let log = dir.path().join("d.jsonl");
    let Some(tlog) = common::shared_data("tlogs/ardusub-small.tlog") else {
        return;
    };
    let out = output(
        driftguard()
            .arg("replay")
            .arg(&tlog)
            .arg("--decision-log")
            .arg(&log),
    );
    assert!(out.ok, "{}", out.stderr);
    assert!(out.stderr.contains("INFO"), "{}", out.stderr);
    assert!(!out.stderr.contains('\u{1b}'), "{:?}", out.stderr);
}

#[test]
fn rehearse_explains_its_table() {
    let out = output(driftguard().args(["rehearse", "--attacked-only", "--log", "warn"]));
    assert!(out.ok, "{}", out.stderr);
    assert!(!out.stderr.contains('\u{1b}'), "{:?}", out.stderr);
    let text = &out.stdout;
    assert!(
        text.lines().all(|l| l == l.trim_end()),
        "trailing spaces:\n{text}"
    );
    assert!(
        text.lines().next().unwrap().contains("offset@alarm"),
        "{text}"
    );
    assert!(
        text.contains("episode 1 (seed 1): drift attack detected"),
        "{text}"
    );
    assert!(
        text.contains("left-arena (flew out of the scene's bounds"),
        "{text}"
    );
    assert!(
        text.contains("t_us is vehicle time since boot, 1 s more"),
        "{text}"
    );
    assert!(text.contains("\n1 episode, "), "{text}");
    let json =
        output(driftguard().args(["rehearse", "--attacked-only", "--json", "--log", "warn"]));
    assert!(json.ok, "{}", json.stderr);
    let v: serde_json::Value = serde_json::from_str(json.stdout.trim()).unwrap();
    assert_eq!(v["alarm_s"].as_f64(), Some(20.0), "{v}");
    assert!(!json.stdout.contains("99999"), "{}", json.stdout);
}

#[test]
fn replay_refuses_what_is_not_a_tlog_and_an_unwritable_log_first() {
    // Issue 11, defect 9: an empty file, a CSV and random bytes exited 0 with
    // "records: 0"; an unwritable --decision-log failed after the whole report; an OS
    // error was printed twice.
    let dir = common::TempDir::new("replay-refusals");
    let empty = dir.join("empty.tlog");
    std::fs::write(&empty, b"").unwrap();
    let csv = dir.join("q.csv");
    std::fs::write(&csv, b"t_us,tick,q\n1000000,1,0.25\n1200000,2,0.26\n").unwrap();
    let random = dir.join("random.tlog");
    let mut rng = driftguard_sitl::rng::seeded(9);
    let bytes: Vec<u8> = (0..4096)
        .map(|_| (driftguard_sitl::rng::uniform(&mut rng) * 256.0) as u8)
        .collect();
    std::fs::write(&random, bytes).unwrap();
    for file in [&empty, &csv, &random] {
        let out = output(driftguard().arg("replay").arg(file));
        assert!(!out.ok, "{}", file.display());
        assert!(out.stdout.is_empty(), "no report: {}", out.stdout);
        assert!(
            out.stderr.trim().lines().count() == 1 && out.stderr.contains("no MAVLink record"),
            "{}",
            out.stderr
        );
    }
    let Some(tlog) = common::shared_data("tlogs/ardusub-small.tlog") else {
        return;
    };
    let out = output(
        driftguard()
            .arg("replay")
            .arg(&tlog)
            .arg("--decision-log")
            .arg(dir.join("missing-dir/d.jsonl")),
    );
    assert!(!out.ok);
    assert!(
        out.stdout.is_empty(),
        "said before the report: {}",
        out.stdout
    );
    let line = out.stderr.trim();
    assert!(
        line.starts_with("driftguard: error: --decision-log "),
        "{line}"
    );
    assert_eq!(
        line.matches("os error").count(),
        1,
        "the OS error once: {line}"
    );
    let out = output(driftguard().arg("replay").arg(dir.join("nope.tlog")));
    assert_eq!(out.stderr.matches("os error").count(), 1, "{}", out.stderr);
}
