//! A model directory without the detector calibration (the `detectors` table of
//! model.json, e.g. a freshly retrained model) makes `monitor`, `replay` and
//! `rehearse` refuse to start with one line that says how to regenerate it: the
//! default primary `bocpd_dq` is built from that table, and there is no silent
//! fallback to a detector that does not alarm.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::path::Path;
use std::process::Command;

/// A copy of the shipped model without its `detectors` table.
fn uncalibrated(dir: &Path) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/model");
    for f in ["actor.safetensors", "critic.safetensors"] {
        std::fs::copy(src.join(f), dir.join(f)).unwrap();
    }
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(src.join("model.json")).unwrap()).unwrap();
    assert!(
        meta.get("detectors").is_some(),
        "the shipped model is calibrated"
    );
    meta.as_object_mut().unwrap().remove("detectors");
    std::fs::write(
        dir.join("model.json"),
        serde_json::to_string_pretty(&meta).unwrap(),
    )
    .unwrap();
}

fn refuses(args: &[&str], model: &Path) {
    // `monitor` keeps its state under XDG_STATE_HOME by default: never the real home.
    let out = Command::new(env!("CARGO_BIN_EXE_driftguard"))
        .env("XDG_STATE_HOME", model.join("xdg"))
        .args(args)
        .arg("--model")
        .arg(model)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} must refuse: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one line: {stderr}");
    let want = format!("run `driftguard calibrate --model {}`", model.display());
    assert!(lines[0].contains(&want), "{args:?}: {}", lines[0]);
    assert!(lines[0].contains("bocpd_dq"), "{}", lines[0]);
}

#[test]
fn monitor_replay_and_rehearse_refuse_an_uncalibrated_model() {
    let dir = common::TempDir::new("uncalibrated-model");
    uncalibrated(dir.path());
    let log = dir.path().join("d.jsonl");
    let tlog = common::shared_data("tlogs/ardusub-small.tlog")
        .unwrap_or_else(|| Path::new("ardusub-small.tlog").to_owned());
    refuses(&["monitor", "--connect", "udpin:127.0.0.1:0"], dir.path());
    refuses(
        &[
            "replay",
            tlog.to_str().unwrap(),
            "--decision-log",
            log.to_str().unwrap(),
        ],
        dir.path(),
    );
    refuses(&["rehearse", "--log", "error"], dir.path());
    // With the paper's detector chosen explicitly, the same model runs.
    let cfg = dir.path().join("paper.toml");
    std::fs::write(&cfg, "[detector]\nprimary = \"bocpd\"\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_driftguard"))
        .args(["replay", tlog.to_str().unwrap(), "--decision-log"])
        .arg(&log)
        .arg("--model")
        .arg(dir.path())
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
