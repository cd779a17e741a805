#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
//! `driftguard eval` end to end on a tiny configuration: every output
//! exists and parses (not the numbers), and `--shard K/N` + `eval merge`
//! give byte-identical metrics to one run, whatever the thread count.

mod common;
use common::{Out, TempDir, driftguard, output};

use std::path::{Path, PathBuf};

/// A directory for `eval --out` that does not exist yet, inside a temp dir that
/// removes itself.
fn out_dir(tag: &str) -> (TempDir, PathBuf) {
    let tmp = TempDir::new(&format!("eval-{tag}"));
    let out = tmp.join("out");
    (tmp, out)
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

fn eval(extra: &[&str], out: &Path) -> Out {
    let o = output(
        driftguard()
            .arg("eval")
            .args(SMALL)
            .args(extra)
            .arg("--out")
            .arg(out),
    );
    assert!(o.ok, "eval failed: {}", o.stderr);
    o
}

#[test]
fn smoke_eval_writes_every_output() {
    let (_tmp, out) = out_dir("smoke");
    let o = eval(&[], &out);
    let stdout = o.stdout;
    assert!(stdout.contains("wall time"), "{stdout}");
    for f in [
        "fig2_training.png",
        "fig3_q_distribution.png",
        "fig4_q_time.png",
        "fig5_detection.png",
        "fig6_ins.png",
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
    // The mission headline is the default response's outcome, the same number as
    // the paper's-drift `extnav` row of the fallback comparison.
    let mission = &m["mission"];
    assert_eq!(mission["response"], "extnav");
    assert_eq!(mission["with_response"]["flights"], 2);
    assert_eq!(
        mission["with_response"],
        m["fallbacks"]["by_level"]["drift"]["extnav"]["outcomes"]
    );
    assert_eq!(mission["with_ekf_source"]["flights"], 2);
    assert!(
        stdout.contains(&format!(
            "{:.3} with `extnav` (the default response)",
            mission["with_response"]["goal"].as_f64().unwrap()
        )),
        "{stdout}"
    );
    let md = std::fs::read_to_string(out.join("metrics.md")).unwrap();
    assert!(md.contains("## Metric definitions") && md.contains("lstm_ae`: MISSING"));
    let lines = std::fs::read_to_string(out.join("episodes.jsonl")).unwrap();
    for l in lines.lines() {
        let _: serde_json::Value = serde_json::from_str(l).unwrap();
    }
}

#[test]
fn shards_merged_equal_one_run_and_threads_do_not_matter() {
    let (_one, one) = out_dir("one");
    eval(&["--threads", "1"], &one);
    let ((_a, a), (_b, b)) = (out_dir("shard1"), out_dir("shard2"));
    eval(&["--shard", "1/2", "--threads", "2"], &a);
    eval(&["--shard", "2/2", "--threads", "2"], &b);
    assert!(
        !a.join("metrics.json").exists(),
        "a shard writes no metrics"
    );
    let (_merged, merged) = out_dir("merged");
    let o = output(
        driftguard()
            .args(["eval", "merge"])
            .arg(&b)
            .arg(&a)
            .arg("--out")
            .arg(&merged),
    );
    o.success();
    for f in ["metrics.json", "episodes.jsonl", "metrics.md"] {
        let same = std::fs::read(one.join(f)).unwrap() == std::fs::read(merged.join(f)).unwrap();
        assert!(same, "{f} differs between one run and the merged shards");
    }
    // A missing shard is refused with one line naming the problem.
    let (_bad, bad_out) = out_dir("bad");
    let bad = output(
        driftguard()
            .args(["eval", "merge"])
            .arg(&a)
            .arg("--out")
            .arg(bad_out),
    );
    assert!(!bad.ok);
    let err = bad.stderr;
    assert!(err.contains("merge"), "{err}");
}

#[test]
fn seeds_outside_the_test_range_are_refused() {
    let (_tmp, out) = out_dir("seed");
    let o = output(
        driftguard()
            .arg("eval")
            .args(SMALL)
            .args(["--seed", "900000000", "--out"])
            .arg(&out),
    );
    assert!(!o.ok);
    assert!(o.stderr.contains("--seed 900000000"));
}
