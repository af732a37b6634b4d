//! Issue 15's fuzz-style test of the configuration: any value of any type in any field of the
//! run file is either a configuration every part can start from (the scenario builds, resets
//! and steps; the shapes the transport sizes from are computed) or an error naming the field
//! or file; never a panic.

use proptest::prelude::*;
use run_config::RunConfig;
use swarm_env::policy::{Policy, RandomPolicy};

/// Every (section, field) of the run file, from the default configuration itself, so a new
/// field is fuzzed without touching this test.
fn fields() -> Vec<(String, String)> {
    let text = RunConfig::default().to_toml_string();
    let table: toml::Table = toml::from_str(&text).unwrap();
    let mut out = Vec::new();
    for (section, value) in &table {
        if let toml::Value::Table(t) = value {
            for (field, v) in t {
                match v {
                    // Nested tables ([env.obstruction], [env.airframe]): their fields.
                    toml::Value::Table(inner) => {
                        for f in inner.keys() {
                            out.push((format!("{section}.{field}"), f.clone()));
                        }
                    }
                    _ => out.push((section.clone(), field.clone())),
                }
            }
        }
    }
    out
}

/// A TOML value of any kind, hostile ones included.
fn any_value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        (0i64..100).prop_map(|v| v.to_string()),
        prop_oneof![
            Just("nan".to_string()),
            Just("inf".to_string()),
            Just("-inf".to_string()),
            Just("1e308".to_string()),
            Just("-0.0".to_string()),
            Just("1e-300".to_string()),
        ],
        (-1e4f64..1e4).prop_map(|v| format!("{v:?}")),
        any::<bool>().prop_map(|v| v.to_string()),
        "[a-z_]{0,12}".prop_map(|v| format!("{v:?}")),
        prop::collection::vec(-5i64..5000, 0..4).prop_map(|v| format!("{v:?}")),
        prop::collection::vec(prop::collection::vec(-100.0f64..2000.0, 0..4), 0..4)
            .prop_map(|v| format!("{v:?}")),
    ]
}

proptest! {
    // A fixed seed: the same 2000 cases on every machine, and no regression files.
    #![proptest_config(ProptestConfig {
        cases: 2000,
        rng_seed: proptest::test_runner::RngSeed::Fixed(15),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn any_field_any_value_starts_or_is_a_named_error(
        picks in prop::collection::vec((any::<prop::sample::Index>(), any_value()), 1..4)
    ) {
        let all = fields();
        let mut chosen: Vec<(String, String, String)> = picks
            .iter()
            .map(|(i, v)| {
                let (s, f) = i.get(&all).clone();
                (s, f, v.clone())
            })
            .collect();
        chosen.sort();
        chosen.dedup_by(|a, b| a.0 == b.0 && a.1 == b.1);
        let mut text = String::new();
        let mut open = "";
        for (section, field, value) in &chosen {
            if section != open {
                text.push_str(&format!("[{section}]\n"));
                open = section;
            }
            text.push_str(&format!("{field} = {value}\n"));
        }
        match RunConfig::from_toml_str(&text, "fuzz.toml") {
            Err(e) => {
                let message = e.to_string();
                prop_assert!(message.contains("fuzz.toml"), "{message}");
                // A cross-field rule may name the other field (`gu_max_step_m` against a
                // 1 m area): any field of the file is a name.
                let named = all.iter().any(|(_, f)| message.contains(f.as_str()))
                    || message.contains("TOML parse error");
                prop_assert!(named, "{message} names no field");
            }
            Ok(config) => {
                // Small scenarios step; a huge one (e.g. 10⁴ GUs) only needs to build.
                let mut env = swarm_env::SwarmEnv::new(config.env.clone()).unwrap();
                let small = config.env.num_users * config.env.num_uavs <= 10_000;
                if small {
                    let mut policy = RandomPolicy::new(&config.env, 1);
                    let mut action = swarm_env::JointAction::idle(&config.env);
                    let obs = env.reset(3).to_vec();
                    policy.act(&obs, &mut action);
                    env.step(&action).unwrap();
                }
                let shape = config.fragment_shape(config.run.envs_per_actor, config.fragment_steps());
                let _ = shape.payload_len(0, 0);
                prop_assert!(config.mahppo.minibatch_plan(config.mahppo.buffer_size).1 >= 1);
            }
        }
    }
}
