//! Property tests of the readers a user can feed files to: the run configuration
//! (TOML and `--set`), scenario files (JSON) and checkpoints or model files (binary).
//! Arbitrary bytes and arbitrary mutations of valid files never panic: each is refused
//! with a message or accepted as a value that is itself valid.

use std::path::PathBuf;

use proptest::prelude::*;

use airsep::checkpoint::{self, Kind, ModelFile};
use airsep::config::SimConfig;
use airsep::run_config::RunConfig;
use airsep::sim::Scenario;
use airsep::training::TrainState;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 256,
        failure_persistence: None,
        // The same cases on every run: a red CI is then a property that fails, never the
        // luck of the draw.
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x005e_eda1_25e9),
        ..ProptestConfig::default()
    }
}

/// A byte-level edit of a valid file: overwrite, insert, delete or cut.
#[derive(Debug, Clone)]
enum Edit {
    Set(usize, u8),
    Insert(usize, u8),
    Delete(usize),
    Cut(usize),
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let edit = prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Set(i, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
        any::<usize>().prop_map(Edit::Delete),
        any::<usize>().prop_map(Edit::Cut),
    ];
    proptest::collection::vec(edit, 1..6)
}

fn apply(bytes: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut v = bytes.to_vec();
    for e in edits {
        let n = v.len().max(1);
        match *e {
            Edit::Set(i, b) if !v.is_empty() => v[i % n] = b,
            Edit::Insert(i, b) => v.insert(i % (v.len() + 1), b),
            Edit::Delete(i) if !v.is_empty() => {
                v.remove(i % n);
            }
            Edit::Cut(i) => v.truncate(i % (v.len() + 1)),
            _ => {}
        }
    }
    v
}

fn scratch_file(tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!("airsep-prop-{tag}-{}", std::process::id()))
}

/// Loads `bytes` as a configuration file; an accepted one must validate and survive a
/// round trip through `config.toml` text.
fn check_config(bytes: &[u8], path: &PathBuf) -> Result<(), TestCaseError> {
    std::fs::write(path, bytes).unwrap();
    match RunConfig::load(Some(path), &[]) {
        Ok(cfg) => {
            prop_assert!(cfg.validate().is_ok());
            let back: RunConfig = toml::from_str(&cfg.to_toml()).unwrap();
            prop_assert_eq!(back, cfg);
        }
        Err(e) => prop_assert!(!e.to_string().is_empty()),
    }
    Ok(())
}

fn scenario_text() -> (String, SimConfig) {
    let cfg = SimConfig::default();
    let s = Scenario::generate(&cfg, 7).unwrap();
    (serde_json::to_string_pretty(&s.to_json(&cfg)).unwrap(), cfg)
}

fn check_scenario(text: &str, base: &SimConfig) -> Result<(), TestCaseError> {
    match Scenario::parse(text, "prop.json", base) {
        Ok((s, cfg)) => {
            prop_assert!(cfg.validate().is_ok());
            let again = serde_json::to_string(&s.to_json(&cfg)).unwrap();
            prop_assert!(Scenario::parse(&again, "again.json", base).is_ok());
        }
        Err(e) => prop_assert!(e.to_string().contains("prop.json")),
    }
    Ok(())
}

fn small_state() -> TrainState {
    let mut cfg = RunConfig::default();
    cfg.dqn.replay_capacity = 64;
    cfg.dqn.learning_starts = 32;
    cfg.dqn.hidden_sizes = vec![8];
    airsep::training::Learner::new(cfg).unwrap().state
}

fn check_checkpoint(bytes: &[u8]) -> Result<(), TestCaseError> {
    match checkpoint::decode::<TrainState>(bytes, Kind::Train, "prop.bin") {
        Ok(s) => prop_assert!(airsep::training::Learner::from_state(s).is_ok()),
        Err(e) => prop_assert!(e.to_string().contains("prop.bin")),
    }
    match checkpoint::decode::<ModelFile>(bytes, Kind::Model, "prop.bin") {
        Ok(m) => prop_assert!(m.net.num_params() > 0),
        Err(e) => prop_assert!(e.to_string().contains("prop.bin")),
    }
    Ok(())
}

/// `bytes` with the header's length and checksum made to fit whatever the payload now
/// is, so the payload decoder itself meets the damage.
fn reseal(mut bytes: Vec<u8>) -> Vec<u8> {
    const HEADER: usize = 25;
    if bytes.len() >= HEADER {
        let len = (bytes.len() - HEADER) as u64;
        let crc = crc32fast::hash(&bytes[HEADER..]);
        bytes[13..21].copy_from_slice(&len.to_le_bytes());
        bytes[21..25].copy_from_slice(&crc.to_le_bytes());
    }
    bytes
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn config_files_of_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        check_config(&bytes, &scratch_file("cfg-bytes"))?;
    }

    #[test]
    fn mutated_config_files(edits in edits()) {
        let mut cfg = RunConfig::default();
        cfg.train.env_steps = 1000;
        check_config(&apply(cfg.to_toml().as_bytes(), &edits), &scratch_file("cfg-edit"))?;
    }

    #[test]
    fn arbitrary_overrides(key in "[a-z_.]{0,24}", value in ".{0,24}") {
        match RunConfig::load(None, &[format!("{key}={value}")]) {
            Ok(cfg) => prop_assert!(cfg.validate().is_ok()),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn scenario_files_of_arbitrary_text(text in ".{0,300}") {
        check_scenario(&text, &SimConfig::default())?;
    }

    #[test]
    fn mutated_scenario_files(edits in edits()) {
        let (text, base) = scenario_text();
        let bytes = apply(text.as_bytes(), &edits);
        check_scenario(&String::from_utf8_lossy(&bytes), &base)?;
    }

    #[test]
    fn checkpoints_of_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        check_checkpoint(&bytes)?;
        check_checkpoint(&reseal(bytes))?;
    }

    #[test]
    fn mutated_checkpoints(edits in edits()) {
        thread_local! {
            static GOOD: Vec<u8> = checkpoint::encode(Kind::Train, &small_state());
        }
        let bytes = GOOD.with(|g| apply(g, &edits));
        check_checkpoint(&bytes)?;
        check_checkpoint(&reseal(bytes))?;
    }

    #[test]
    fn mutated_model_files(edits in edits()) {
        let state = small_state();
        let model = ModelFile {
            layout: "thesis35".into(),
            net: state.agent.online().clone(),
            provenance: "prop".into(),
            levers: Default::default(),
        };
        let bytes = apply(&checkpoint::encode(Kind::Model, &model), &edits);
        check_checkpoint(&bytes)?;
        check_checkpoint(&reseal(bytes))?;
    }
}
