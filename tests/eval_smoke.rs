#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
//! `driftguard eval` end to end on a tiny configuration: every output
//! exists and parses (not the numbers), and `--shard K/N` + `eval merge`
//! give byte-identical metrics to one run, whatever the thread count.

use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("driftguard-eval-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const SMALL: [&str; 16] = [
    "--episodes",
    "2",
    "--nominal-flights",
    "2",
    "--sweep-episodes",
    "1",
    "--rates",
    "2",
    "--durations",
    "100",
    "--calibration-flights",
    "3",
    "--calibration-attacked",
    "2",
    "--no-lstm-ae",
    "--quiet",
];

fn eval(extra: &[&str], out: &Path) -> std::process::Output {
    let o = Command::new(env!("CARGO_BIN_EXE_driftguard"))
        .arg("eval")
        .args(SMALL)
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "eval failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

#[test]
fn smoke_eval_writes_every_output() {
    let out = tmp("smoke");
    let o = eval(&[], &out);
    let stdout = String::from_utf8(o.stdout).unwrap();
    assert!(stdout.contains("wall time"), "{stdout}");
    for f in [
        "fig2_training.png",
        "fig3_q_distribution.png",
        "fig4_q_time.png",
        "fig5_detection.png",
    ] {
        let png = std::fs::read(out.join(f)).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{f}");
    }
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["episodes"], 2);
    assert_eq!(m["attack"], "drift");
    for det in ["bocpd", "page_hinkley", "threshold"] {
        let d = &m["detectors"][det];
        for k in ["accuracy", "fnr", "fpr"] {
            assert!(d[k]["mean"].is_number(), "{det}.{k}: {d}");
            assert!(d[k]["std"].is_number(), "{det}.{k}");
        }
        assert!(d["delay_steps"].get("median").is_some());
        assert!(d["delay_steps"].get("p95").is_some());
        assert!(d["detected_fraction"].is_number());
        assert!(d["false_alarm_episodes"].is_number());
    }
    assert!(m["nominal"]["flight_hours"].as_f64().unwrap() > 0.0);
    assert!(m["attacks"]["jump"].is_object());
    assert!(m["drift_rate"]["2"].is_object());
    assert!(m["mission"]["with_fallback"]["flights"] == 2);
    let md = std::fs::read_to_string(out.join("metrics.md")).unwrap();
    assert!(md.contains("## Metric definitions") && md.contains("lstm_ae`: MISSING"));
    let lines = std::fs::read_to_string(out.join("episodes.jsonl")).unwrap();
    for l in lines.lines() {
        let _: serde_json::Value = serde_json::from_str(l).unwrap();
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn shards_merged_equal_one_run_and_threads_do_not_matter() {
    let one = tmp("one");
    eval(&["--threads", "1"], &one);
    let (a, b) = (tmp("shard1"), tmp("shard2"));
    eval(&["--shard", "1/2", "--threads", "2"], &a);
    eval(&["--shard", "2/2", "--threads", "2"], &b);
    assert!(
        !a.join("metrics.json").exists(),
        "a shard writes no metrics"
    );
    let merged = tmp("merged");
    let o = Command::new(env!("CARGO_BIN_EXE_driftguard"))
        .args(["eval", "merge"])
        .arg(&b)
        .arg(&a)
        .arg("--out")
        .arg(&merged)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["metrics.json", "episodes.jsonl", "metrics.md"] {
        let same = std::fs::read(one.join(f)).unwrap() == std::fs::read(merged.join(f)).unwrap();
        assert!(same, "{f} differs between one run and the merged shards");
    }
    // A missing shard is refused with one line naming the problem.
    let bad = Command::new(env!("CARGO_BIN_EXE_driftguard"))
        .args(["eval", "merge"])
        .arg(&a)
        .arg("--out")
        .arg(tmp("bad"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("merge"), "{err}");
    for d in [one, a, b, merged] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn seeds_outside_the_test_range_are_refused() {
    let out = tmp("seed");
    let o = Command::new(env!("CARGO_BIN_EXE_driftguard"))
        .arg("eval")
        .args(SMALL)
        .args(["--seed", "900000000", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--seed 900000000"));
}
