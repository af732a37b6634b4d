//! Run files that build on each other: `extends = "attention.toml"` at the top of a file takes
//! every field of that file (path relative to this one), and this file's fields replace or add
//! to them, table by table. Chains may be as long as needed; a cycle, a file that cannot be
//! read and an `extends` that is not a string are errors naming the chain.
//!
//! Files given one after another (`--config deploy/entity.toml --config deploy/scale/m10.toml`)
//! are layered the same way: each over the ones before ([`resolve_layers`]), so a scenario file
//! that holds only `[env]` composes with any learning configuration.

use std::path::{Path, PathBuf};

use crate::RunConfigError;

/// The top-level key of a run file that names the file it builds on.
pub const EXTENDS_KEY: &str = "extends";

/// The TOML of `path` with every file it extends merged under it, and the chain of files
/// (`path` first).
pub(crate) fn resolve(path: &Path) -> Result<(toml::Table, Vec<PathBuf>), RunConfigError> {
    let mut chain = Vec::new();
    let table = load(path, &mut chain)?;
    Ok((table, chain))
}

/// The TOML of `paths` layered in order: each file (with the files it extends under it)
/// over the ones before, as if it extended the file before it; and every file read.
pub(crate) fn resolve_layers(
    paths: &[PathBuf],
) -> Result<(toml::Table, Vec<PathBuf>), RunConfigError> {
    let mut merged = toml::Table::new();
    let mut read = Vec::new();
    for path in paths {
        let (table, chain) = resolve(path)?;
        merge(&mut merged, table);
        read.extend(chain);
    }
    Ok((merged, read))
}

/// How layered files read in errors: `a.toml + b.toml`.
pub(crate) fn describe_layers(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(" + ")
}

/// How a chain reads in errors: `a.toml → b.toml → c.toml`.
pub(crate) fn describe(chain: &[PathBuf]) -> String {
    chain
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(" → ")
}

fn load(path: &Path, chain: &mut Vec<PathBuf>) -> Result<toml::Table, RunConfigError> {
    let extends_error = |chain: &[PathBuf], message: String| RunConfigError::Extends {
        chain: describe(chain),
        message,
    };
    // Files are told apart by their canonical path, so `./a.toml` and `a.toml` are one.
    let canonical = path.canonicalize().map_err(|source| {
        if chain.is_empty() {
            RunConfigError::Io {
                path: path.to_path_buf(),
                source,
            }
        } else {
            extends_error(
                chain,
                format!("cannot read {}, which it extends: {source}", path.display()),
            )
        }
    })?;
    let seen = chain
        .iter()
        .any(|p| p.canonicalize().is_ok_and(|c| c == canonical));
    chain.push(path.to_path_buf());
    if seen {
        return Err(extends_error(chain, "is a cycle".into()));
    }
    let text = std::fs::read_to_string(path).map_err(|source| RunConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut table: toml::Table =
        text.parse()
            .map_err(|e: toml::de::Error| RunConfigError::Parse {
                origin: path.display().to_string(),
                message: e.to_string(),
            })?;
    let Some(base) = table.remove(EXTENDS_KEY) else {
        return Ok(table);
    };
    let toml::Value::String(base) = base else {
        return Err(extends_error(
            chain,
            format!("`{EXTENDS_KEY}` must be a file name in quotes, got {base}"),
        ));
    };
    let base_path = path.parent().unwrap_or(Path::new(".")).join(base);
    let mut merged = load(&base_path, chain)?;
    merge(&mut merged, table);
    Ok(merged)
}

/// `over`'s fields replace `base`'s; tables are merged key by key, anything else (numbers,
/// strings, arrays) is replaced whole.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RunConfig;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("swarmrl-extends-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("sub")).unwrap();
        d
    }

    #[test]
    fn a_file_states_only_what_it_changes_and_the_last_file_wins() {
        let d = dir("chain");
        std::fs::write(
            d.join("base.toml"),
            "[env]\nnum_users = 12\nslots_per_episode = 30\n[mahppo]\nactor_trunk = [64, 64]\n",
        )
        .unwrap();
        // Relative to the extending file, in another directory.
        std::fs::write(
            d.join("sub/middle.toml"),
            "extends = \"../base.toml\"\n[env]\nnum_users = 10\n[mahppo]\nactor_trunk = [32]\n",
        )
        .unwrap();
        std::fs::write(
            d.join("top.toml"),
            "extends = \"sub/middle.toml\"\n[run]\nenvs_per_actor = 2\n",
        )
        .unwrap();
        let c = RunConfig::parse_file(&d.join("top.toml")).unwrap();
        let mut expected = RunConfig::default();
        expected.env.num_users = 10; // middle over base
        expected.env.slots_per_episode = 30; // base, untouched by the others
        expected.mahppo.actor_trunk = vec![32]; // an array is replaced, not merged
        expected.run.envs_per_actor = 2;
        assert_eq!(c, expected);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn cycles_missing_files_and_bad_values_name_the_chain() {
        let d = dir("errors");
        let write = |name: &str, text: &str| std::fs::write(d.join(name), text).unwrap();
        write("a.toml", "extends = \"b.toml\"\n");
        write("b.toml", "extends = \"./a.toml\"\n");
        let e = RunConfig::parse_file(&d.join("a.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("a.toml → ") && e.contains("b.toml → ") && e.ends_with("is a cycle"),
            "{e}"
        );
        write("self.toml", "extends = \"self.toml\"\n");
        let e = RunConfig::parse_file(&d.join("self.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("is a cycle"), "{e}");

        write("lost.toml", "extends = \"nowhere.toml\"\n");
        let e = RunConfig::parse_file(&d.join("lost.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("lost.toml") && e.contains("cannot read") && e.contains("nowhere.toml"),
            "{e}"
        );
        write("number.toml", "extends = 3\n");
        let e = RunConfig::parse_file(&d.join("number.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("must be a file name in quotes"), "{e}");
        // An unknown field of a base file is still named (after the merge).
        write("typo.toml", "[env]\nnum_userz = 3\n");
        write("uses-typo.toml", "extends = \"typo.toml\"\n");
        let e = RunConfig::parse_file(&d.join("uses-typo.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("num_userz") && e.contains("uses-typo.toml"),
            "{e}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}
