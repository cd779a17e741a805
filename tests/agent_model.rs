//! The shipped model and the model loader: the embedded files load and fly
//! held-out seeds; the loader refuses missing, truncated, wrongly shaped and
//! non-finite files with the matching typed error.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{TempDir, fixture};

use driftguard::agent::model::{ACTOR_FILE, CRITIC_FILE, META_FILE, net_to_safetensors};
use driftguard::agent::{Model, ModelError, TEST_SEED_BASE};
use driftguard::nn::Mlp;
use driftguard::train::{fly_episode, summarise};
use driftguard_sitl::scenario::Scenario;
use driftguard_sitl::world::Outcome;

/// A fresh copy of the shipped model directory in a temp dir.
fn copy_model(tag: &str) -> TempDir {
    let dir = TempDir::new(&format!("model-{tag}"));
    for f in [ACTOR_FILE, CRITIC_FILE, META_FILE] {
        std::fs::copy(fixture("model").join(f), dir.join(f)).unwrap();
    }
    dir
}

#[test]
fn shipped_model_loads_from_disk_and_embedded_identically() {
    let disk = Model::load(&fixture("model")).unwrap();
    let embedded = Model::shipped().unwrap();
    assert_eq!(disk.actor, embedded.actor);
    assert_eq!(disk.critic, embedded.critic);
    assert_eq!(disk.meta, embedded.meta);
    assert_eq!(
        disk.actor.dims(),
        &[9, disk.meta.hidden, disk.meta.hidden, 3]
    );
    assert_eq!(
        disk.critic.dims(),
        &[12, disk.meta.hidden, disk.meta.hidden, 1]
    );
    let cal = disk.meta.calibration.expect("shipped model is calibrated");
    assert!(cal.sigma0 > 0.0 && cal.mu0.is_finite());
}

#[test]
fn shipped_model_flies_held_out_seeds() {
    // A small CI-sized sample of the held-out range; the full 200-seed
    // quality bar is measured with `driftguard fly` (docs/measurements.md).
    let model = Model::shipped().unwrap();
    let scenario = Scenario::paper().unwrap();
    let recs: Vec<_> = (0..6)
        .map(|j| fly_episode(&model, &scenario, None, TEST_SEED_BASE + 7919 * j).unwrap())
        .collect();
    let s = summarise(&recs);
    assert_eq!(s.success_rate, 1.0, "{recs:?}");
    assert!(
        recs.iter()
            .all(|r| r.outcome == Outcome::Goal && r.q.len() == r.steps)
    );
    // The critic's value rises towards the goal (Fig 4's nominal shape).
    let q = &recs[0].q;
    assert!(
        q[q.len() - 1] > q[0] + 10.0,
        "q from {} to {}",
        q[0],
        q[q.len() - 1]
    );
}

#[test]
fn round_trip_save_load_is_exact() {
    let model = Model::shipped().unwrap();
    let tmp = TempDir::new("model-rt");
    // A directory that does not exist yet: `save` makes it.
    let dir = tmp.join("model");
    model.save(&dir).unwrap();
    let back = Model::load(&dir).unwrap();
    assert_eq!(back.actor, model.actor);
    assert_eq!(back.meta, model.meta);
    for f in [ACTOR_FILE, CRITIC_FILE] {
        assert_eq!(
            std::fs::read(dir.join(f)).unwrap(),
            std::fs::read(fixture("model").join(f)).unwrap()
        );
    }
}

#[test]
fn missing_file_is_refused() {
    let dir = copy_model("missing");
    std::fs::remove_file(dir.join(CRITIC_FILE)).unwrap();
    let err = Model::load(&dir).unwrap_err();
    assert!(
        matches!(&err, ModelError::Read { path, .. } if path.ends_with(CRITIC_FILE)),
        "{err}"
    );
    assert!(!err.to_string().contains('\n'));
}

#[test]
fn truncated_tensors_are_refused() {
    let dir = copy_model("truncated");
    let bytes = std::fs::read(dir.join(ACTOR_FILE)).unwrap();
    std::fs::write(dir.join(ACTOR_FILE), &bytes[..bytes.len() - 100]).unwrap();
    let err = Model::load(&dir).unwrap_err();
    assert!(
        matches!(&err, ModelError::Tensors { file, .. } if file.ends_with(ACTOR_FILE)),
        "{err}"
    );
    std::fs::write(dir.join(ACTOR_FILE), &bytes[..5]).unwrap();
    assert!(matches!(
        Model::load(&dir).unwrap_err(),
        ModelError::Tensors { .. }
    ));
}

#[test]
fn wrong_shape_is_refused() {
    let dir = copy_model("shape");
    let model = Model::load(&dir).unwrap();
    let h = model.meta.hidden;
    // An actor with a different hidden width under the same tensor names.
    let wrong = Mlp::zeros(&[9, h + 1, h + 1, 3], model.actor.activations()).unwrap();
    std::fs::write(
        dir.join(ACTOR_FILE),
        net_to_safetensors(&wrong, ACTOR_FILE).unwrap(),
    )
    .unwrap();
    let err = Model::load(&dir).unwrap_err();
    assert!(
        matches!(&err, ModelError::Shape { tensor, .. } if tensor == "fc1.weight"),
        "{err}"
    );
    // Metadata claiming another architecture.
    let dir2 = copy_model("meta-shape");
    let meta = std::fs::read_to_string(dir2.join(META_FILE)).unwrap();
    std::fs::write(
        dir2.join(META_FILE),
        meta.replacen("\"state_dim\": 9", "\"state_dim\": 8", 1),
    )
    .unwrap();
    assert!(matches!(
        Model::load(&dir2).unwrap_err(),
        ModelError::Architecture { .. }
    ));
}

#[test]
fn non_finite_weight_is_refused() {
    let dir = copy_model("nan");
    let mut model = Model::load(&dir).unwrap();
    model.critic.params_mut()[17] = f32::NAN;
    std::fs::write(
        dir.join(CRITIC_FILE),
        net_to_safetensors(&model.critic, CRITIC_FILE).unwrap(),
    )
    .unwrap();
    let err = Model::load(&dir).unwrap_err();
    assert!(
        matches!(&err, ModelError::NonFinite { tensor, index: 17, .. } if tensor == "fc1.weight"),
        "{err}"
    );
}

#[test]
fn bad_metadata_is_refused() {
    let dir = copy_model("meta");
    let meta = std::fs::read_to_string(dir.join(META_FILE)).unwrap();
    std::fs::write(
        dir.join(META_FILE),
        meta.replacen("\"format_version\": 1", "\"format_version\": 99", 1),
    )
    .unwrap();
    assert!(matches!(
        Model::load(&dir).unwrap_err(),
        ModelError::Version { found: 99, .. }
    ));
    std::fs::write(dir.join(META_FILE), &meta[..meta.len() / 2]).unwrap();
    assert!(matches!(
        Model::load(&dir).unwrap_err(),
        ModelError::Meta { .. }
    ));
    std::fs::write(
        dir.join(META_FILE),
        meta.replacen("{", "{\"surprise\": 1,", 1),
    )
    .unwrap();
    assert!(matches!(
        Model::load(&dir).unwrap_err(),
        ModelError::Meta { .. }
    ));
}

#[test]
fn fly_summary_json_has_the_documented_keys_in_order() {
    let model = Model::shipped().unwrap();
    let scenario = Scenario::paper().unwrap();
    let recs = vec![fly_episode(&model, &scenario, None, TEST_SEED_BASE).unwrap()];
    let json = serde_json::to_string(&summarise(&recs)).unwrap();
    let keys: Vec<&str> = json
        .trim_matches(|c| c == '{' || c == '}')
        .split(',')
        .map(|kv| kv.split(':').next().unwrap().trim_matches('"'))
        .collect();
    assert_eq!(
        keys,
        [
            "episodes",
            "success_rate",
            "collision_rate",
            "diverted_rate",
            "timeout_rate",
            "mean_steps",
            "mean_q"
        ]
    );
}

#[test]
fn an_ins_table_without_a_shadow_design_loads_as_the_legacy_design() {
    // Tables written before the design was stored (issue 13's first calibration)
    // were measured with two 12 s shadows: that is what they mean on load.
    use driftguard::agent::model::InsShadowDesign;
    let shipped = Model::shipped().unwrap();
    let ins = shipped.meta.detectors.as_ref().unwrap().ins.unwrap();
    assert_eq!(ins.shadows, InsShadowDesign::DEFAULT);
    assert_eq!(
        ins.false_alarm_flights,
        Some(driftguard::eval::pipeline::INS_FALSE_ALARM_FLIGHTS)
    );
    assert!(ins.rising, "the shipped table has the one-sided alarm");
    let dir = copy_model("legacy-ins");
    let meta = std::fs::read_to_string(dir.join(META_FILE)).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&meta).unwrap();
    let entry = v["detectors"]["ins"].as_object_mut().unwrap();
    assert!(entry.remove("shadows").is_some());
    assert!(entry.remove("false_alarm_flights").is_some());
    assert!(entry.remove("rising").is_some());
    std::fs::write(
        dir.join(META_FILE),
        serde_json::to_string_pretty(&v).unwrap(),
    )
    .unwrap();
    let old = Model::load(&dir).unwrap();
    let ins = old.meta.detectors.as_ref().unwrap().ins.unwrap();
    assert_eq!(ins.shadows, InsShadowDesign::LEGACY);
    assert_eq!(ins.false_alarm_flights, None);
    assert!(
        !ins.rising,
        "a table without the rule keeps BOCPD's two-sided alarm"
    );
    // An incomplete design is refused (one line, like any bad model.json).
    v["detectors"]["ins"]["shadows"] = serde_json::json!({"window_s": 32.0});
    std::fs::write(dir.join(META_FILE), serde_json::to_string(&v).unwrap()).unwrap();
    assert!(matches!(
        Model::load(&dir).unwrap_err(),
        ModelError::Meta { .. }
    ));
}
