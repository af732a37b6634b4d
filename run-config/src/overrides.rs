//! `--set section.field=value` overrides of a run configuration, applied after its file: a
//! dotted path into the TOML document and a value parsed as TOML (a bare word that is not TOML,
//! such as `circular`, is taken as a string). An unknown key or a value of the wrong type is
//! the same field-named error as in a file, and names the override it came from.

use serde::Deserialize;

use crate::{RunConfig, RunConfigError};

/// One parsed override: `mahppo.learning_rate=3e-4` is `["mahppo", "learning_rate"]` and
/// the float 3e-4.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// The argument as given, to name it in errors.
    pub arg: String,
    /// The dotted path, split.
    pub path: Vec<String>,
    /// The value.
    pub value: toml::Value,
}

impl Override {
    /// Parses `path=value`.
    pub fn parse(arg: &str) -> Result<Self, RunConfigError> {
        let bad = |message: &str| RunConfigError::Override {
            arg: arg.to_string(),
            message: message.to_string(),
        };
        let (path, raw) = arg
            .split_once('=')
            .ok_or_else(|| bad("expected KEY=VALUE, e.g. mahppo.learning_rate=3e-4"))?;
        let path: Vec<String> = path.trim().split('.').map(str::to_string).collect();
        if path.iter().any(|p| p.is_empty()) {
            return Err(bad(
                "the key is a dotted path such as env.num_users, with no empty part",
            ));
        }
        let raw = raw.trim();
        if raw.is_empty() {
            return Err(bad("the value is empty"));
        }
        let value = match toml::from_str::<toml::Table>(&format!("value = {raw}")) {
            Ok(mut t) => t.remove("value").expect("the key just parsed"),
            // Not TOML: a bare word is the string it spells (`azimuth=circular`).
            Err(_) => toml::Value::String(raw.to_string()),
        };
        Ok(Self {
            arg: arg.to_string(),
            path,
            value,
        })
    }

    /// Sets the value at the path in `doc`, creating tables on the way.
    fn apply(&self, doc: &mut toml::Table) -> Result<(), RunConfigError> {
        let (last, parents) = self.path.split_last().expect("parse refuses an empty path");
        let mut table = doc;
        for (i, key) in parents.iter().enumerate() {
            let entry = table
                .entry(key.clone())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            table = entry
                .as_table_mut()
                .ok_or_else(|| RunConfigError::Override {
                    arg: self.arg.clone(),
                    message: format!("`{}` is a value, not a section", self.path[..=i].join(".")),
                })?;
        }
        table.insert(last.clone(), self.value.clone());
        Ok(())
    }
}

impl RunConfig {
    /// This configuration with `overrides` applied in order. Each is checked as it is applied
    /// (unknown key, wrong type), naming it; ranges and cross-field rules are left to
    /// [`RunConfig::validate`], which the caller runs on the result.
    pub fn with_overrides(&self, overrides: &[Override]) -> Result<Self, RunConfigError> {
        let mut doc = toml::Table::try_from(self).expect("a RunConfig always serialises to TOML");
        let mut config = self.clone();
        for o in overrides {
            o.apply(&mut doc)?;
            crate::strip_retired(&mut doc).map_err(|e| RunConfigError::Override {
                arg: o.arg.clone(),
                message: e.to_string(),
            })?;
            config = RunConfig::deserialize(toml::Value::Table(doc.clone())).map_err(|e| {
                RunConfigError::Override {
                    arg: o.arg.clone(),
                    message: e.to_string().trim_end().to_string(),
                }
            })?;
        }
        Ok(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(args: &[&str]) -> Result<RunConfig, RunConfigError> {
        let overrides = args
            .iter()
            .map(|a| Override::parse(a))
            .collect::<Result<Vec<_>, _>>()?;
        RunConfig::default().with_overrides(&overrides)
    }

    #[test]
    fn a_retired_option_is_named_and_its_kept_value_is_today_s_behaviour() {
        let err = set(&["mahppo.azimuth=turn"]).unwrap_err().to_string();
        assert!(err.contains("--set mahppo.azimuth=turn"), "{err}");
        assert!(err.contains("\"turn\" was retired after commit"), "{err}");
        let err = set(&["mahppo.idle=last_resort"]).unwrap_err().to_string();
        assert!(err.contains("`idle`"), "{err}");
        assert_eq!(set(&["mahppo.idle=always"]).unwrap(), RunConfig::default());
    }

    #[test]
    fn overrides_set_fields_of_every_type_in_order() {
        let c = set(&[
            "mahppo.learning_rate=3e-4",
            "env.num_users=12",
            "run.envs_per_actor = 8",
            "mahppo.init=orthogonal",
            "mahppo.actor_trunk=[64, 32]",
            "env.observation_extras=true",
            "env.num_users=10",
            "mahppo.hold_back_margin=1.0",
        ])
        .unwrap();
        assert_eq!(c.mahppo.learning_rate, 3e-4);
        assert_eq!(c.env.num_users, 10, "the later override wins");
        assert_eq!(c.run.envs_per_actor, 8);
        assert_eq!(c.mahppo.init, mahppo_config::Init::Orthogonal);
        assert_eq!(c.mahppo.actor_trunk, vec![64, 32]);
        assert!(c.env.observation_extras);
        assert_eq!(c.mahppo.hold_back_margin, Some(1.0));
        // Everything else is untouched.
        let mut expected = RunConfig::default();
        expected.mahppo.learning_rate = 3e-4;
        expected.env.num_users = 10;
        expected.run.envs_per_actor = 8;
        expected.mahppo.init = mahppo_config::Init::Orthogonal;
        expected.mahppo.actor_trunk = vec![64, 32];
        expected.env.observation_extras = true;
        expected.mahppo.hold_back_margin = Some(1.0);
        assert_eq!(c, expected);
    }

    #[test]
    fn unknown_keys_bad_values_and_malformed_overrides_are_named_errors() {
        let message = |args: &[&str]| set(args).unwrap_err().to_string();
        let e = message(&["mahppo.learning_rat=3e-4"]);
        assert!(
            e.starts_with("--set mahppo.learning_rat=3e-4: ") && e.contains("learning_rat"),
            "{e}"
        );
        let e = message(&["envv.num_users=3"]);
        assert!(
            e.contains("--set envv.num_users=3") && e.contains("envv"),
            "{e}"
        );
        let e = message(&["env.num_users=twelve"]);
        assert!(
            e.starts_with("--set env.num_users=twelve: ") && e.contains("twelve"),
            "{e}"
        );
        let e = message(&["env.num_users=-3"]);
        assert!(e.starts_with("--set env.num_users=-3: "), "{e}");
        let e = message(&["mahppo.learning_rate.x=1"]);
        assert!(
            e.contains("`mahppo.learning_rate` is a value, not a section"),
            "{e}"
        );
        assert!(message(&["mahppo.learning_rate"]).contains("expected KEY=VALUE"));
        assert!(message(&["mahppo..x=1"]).contains("no empty part"));
        assert!(message(&["env.num_users="]).contains("the value is empty"));
        // The first bad override is the one named, after good ones.
        let e = message(&["env.num_users=12", "run.envs_per_actor=x"]);
        assert!(e.starts_with("--set run.envs_per_actor=x: "), "{e}");
    }

    #[test]
    fn a_range_error_after_overrides_is_left_to_validate_and_names_the_field() {
        let c = set(&["mahppo.learning_rate=-1"]).unwrap();
        let e = c.validate("--set").unwrap_err().to_string();
        assert!(e.contains("learning_rate"), "{e}");
    }
}
