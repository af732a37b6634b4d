//! Options the learning study ruled out and issue 30 retired, with why, so that a file that
//! still names one gets an error saying what became of it rather than serde's "unknown field".
//!
//! An option stays if it is the paper's, a shipped `deploy/*.toml` uses it, or it reproduces a
//! paper number; these were none of the three. Runs, checkpoints and exported policies written
//! before the retirement still name the two retired *fields* at the value that remains
//! (`power_shares = "with_idle"`, `idle = "always"`): such an entry means today's behaviour,
//! so [`check`] lets the reader drop it. Any other value of a retired field, and every retired
//! *variant*, is an error naming the field, the value and the commit of the last build that
//! had it.

/// The last commit whose build had the retired options (results made with them name it).
pub const LAST_COMMIT: &str = "1b711e5";

/// One retired option of the `[mahppo]` section.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Retired {
    /// The field.
    pub field: &'static str,
    /// The retired value; `None` when the whole field went.
    pub value: Option<&'static str>,
    /// For a retired field, the value that remains (its behaviour is now the only one).
    pub kept: Option<&'static str>,
    /// What the study found.
    pub why: &'static str,
}

/// Every retired option, in the order of `deploy/default.toml`.
pub const RETIRED: &[Retired] = &[
    Retired {
        field: "azimuth",
        value: Some("circular"),
        kept: None,
        why: "θ = π x mod 2π made turning easy and, with turns costing thrust, did worse \
              (study ablation: 12.62 ± 0.88 against the paper's 13.44 ± 0.75)",
    },
    Retired {
        field: "azimuth",
        value: Some("turn"),
        kept: None,
        why: "a turn from the current heading made the UAVs circle in the wrong places: \
              −2.20 ± 1.22 against attention at 10k (study attention-turn-seed0)",
    },
    Retired {
        field: "power_shares",
        value: None,
        kept: Some("with_idle"),
        why: "the softmax over the N subcarriers only was neutral (study ablation: 12.87 ± \
              0.85 against the paper's 13.44 ± 0.75)",
    },
    Retired {
        field: "idle",
        value: None,
        kept: Some("always"),
        why: "idle only as a last resort did not help: −0.80 ± 0.83 with the pointer head at \
              10k (study pointer-lastresort-seed0)",
    },
    Retired {
        field: "imitation",
        value: Some("heuristic"),
        kept: None,
        why: "cloning the hovering heuristic (10.7 return), which heuristic-loiter (18.5) beats; \
              deploy/imitation.toml clones \"heuristic_loiter\"",
    },
];

/// What a reader does with the `[mahppo]` entry `field = value` (`value` is the entry's
/// string, `None` when it is not a string): `Ok(true)` drop it (a retired field at the value
/// that remains), `Ok(false)` keep it (not retired), or an error naming the field.
pub fn check(field: &str, value: Option<&str>) -> Result<bool, crate::MahppoConfigError> {
    for retired in RETIRED.iter().filter(|r| r.field == field) {
        let Retired {
            field, kept, why, ..
        } = *retired;
        match (retired.value, kept) {
            (None, Some(kept)) if value == Some(kept) => return Ok(true),
            (None, _) => {
                return Err(crate::MahppoConfigError {
                    field,
                    message: format!(
                        "was retired after commit {LAST_COMMIT} ({why}); only \
                         {field} = {:?} remained, which is now the behaviour: remove the line",
                        kept.unwrap_or_default()
                    ),
                })
            }
            (Some(gone), _) if value == Some(gone) => {
                return Err(crate::MahppoConfigError {
                    field,
                    message: format!(
                        "{field} = {gone:?} was retired after commit {LAST_COMMIT} ({why})"
                    ),
                })
            }
            _ => {}
        }
    }
    Ok(false)
}

/// The fields of a `[mahppo]` table, given as `(field, its value if a string)`, that a reader
/// drops ([`check`]); an error for the first other retired option.
pub fn to_drop<'a>(
    entries: impl IntoIterator<Item = (&'a str, Option<&'a str>)>,
) -> Result<Vec<String>, crate::MahppoConfigError> {
    let mut dropped = Vec::new();
    for (field, value) in entries {
        if check(field, value)? {
            dropped.push(field.to_string());
        }
    }
    Ok(dropped)
}

#[cfg(test)]
mod tests {
    use super::check;

    #[test]
    fn a_retired_field_at_its_kept_value_is_dropped_and_any_other_is_an_error() {
        assert_eq!(check("power_shares", Some("with_idle")), Ok(true));
        assert_eq!(check("idle", Some("always")), Ok(true));
        let e = check("idle", Some("last_resort")).unwrap_err();
        assert_eq!(e.field, "idle");
        assert!(e.message.contains("retired after commit"), "{}", e.message);
        assert!(e.message.contains("\"always\""), "{}", e.message);
        assert_eq!(
            check("power_shares", None).unwrap_err().field,
            "power_shares"
        );
    }

    #[test]
    fn a_retired_variant_is_an_error_and_the_others_are_kept() {
        let e = check("azimuth", Some("turn")).unwrap_err();
        assert_eq!(e.field, "azimuth");
        assert!(e.message.contains("\"turn\" was retired"), "{}", e.message);
        assert!(check("azimuth", Some("circular")).is_err());
        assert!(check("imitation", Some("heuristic")).is_err());
        assert_eq!(check("azimuth", Some("toward_served")), Ok(false));
        assert_eq!(check("imitation", Some("heuristic_loiter")), Ok(false));
        assert_eq!(check("learning_rate", None), Ok(false));
    }
}
