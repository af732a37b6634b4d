//! The study's tables (issue 12): one row per labelled group of evaluations (e.g. one per
//! seed, pooled), every metric as its mean over all their episodes ± the half-width of its 95%
//! confidence interval, 1.96 · s / √n, read from the evaluations' `episodes.csv`.

use std::path::{Path, PathBuf};

use crate::report::Table;
use crate::ExperimentError;

/// The metrics a study table shows, in column order: `episodes.csv` name and heading.
pub const COLUMNS: [(&str, &str); 9] = [
    ("return", "return"),
    ("final_fairness", "final f̂"),
    ("mean_fairness", "mean f̂"),
    ("energy_kj", "energy (kJ)"),
    ("energy_efficiency", "EE (bit/Hz/J)"),
    ("mean_altitude_m", "altitude (m)"),
    ("mean_speed_mps", "speed (m/s)"),
    ("idle_fraction", "idle draws"),
    ("unserved_users", "unserved GUs"),
];

/// A column beside [`COLUMNS`] that is not a mean over episodes: Jain's index over the rates
/// carried across the evaluation's episodes (SPEC §8), from its `summary.json`, with its
/// interval; shown for rows of one evaluation only (it does not pool).
pub const FAIRNESS_CARRIED: (&str, &str) = ("fairness_carried", "fairness carried");

/// The paper's Exploration (Sec. IV, SPEC §8): mean Jain fairness 0.9808 (the mean over the
/// episode's slots, so it is compared with our `mean_fairness`, not the final f̂) and 19.88 kJ
/// per episode.
pub const PAPER_EXPLORATION: (f64, f64) = (0.9808, 19.88);

/// One labelled group of evaluations, their episodes pooled.
#[derive(Debug, Clone)]
pub struct Row {
    /// What the row is (`paper, 2k episodes`, ...).
    pub label: String,
    /// Evaluation directories pooled.
    pub dirs: Vec<PathBuf>,
    episodes: Vec<Table>,
    /// `fairness_carried` of each evaluation's summary.json: value, interval low and high.
    carried: Vec<Option<(f64, f64, f64)>>,
    /// The evaluation seed of each evaluation's summary.json (`None` without one).
    seeds: Vec<Option<u64>>,
}

impl Row {
    /// Reads `episodes.csv` of every directory in `dirs`.
    pub fn read(label: &str, dirs: &[PathBuf]) -> Result<Self, ExperimentError> {
        let episodes = dirs
            .iter()
            .map(|d| Table::read(&d.join("episodes.csv")))
            .collect::<Result<Vec<_>, _>>()?;
        let carried = dirs.iter().map(|d| read_carried(d)).collect();
        let seeds = dirs.iter().map(|d| read_seed(d)).collect();
        Ok(Self {
            label: label.to_string(),
            dirs: dirs.to_vec(),
            episodes,
            carried,
            seeds,
        })
    }

    /// Episodes pooled.
    pub fn len(&self) -> usize {
        self.episodes
            .iter()
            .map(|t| t.column("return").map_or(0, |c| c.len()))
            .sum()
    }

    /// Whether no episode was read.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Mean and 95% CI half-width of `metric` over the pooled episodes; `None` if an
    /// evaluation lacks the column (one written before the metric existed).
    pub fn stat(&self, metric: &str) -> Option<(f64, f64)> {
        let mut values = Vec::new();
        for t in &self.episodes {
            values.extend(t.column(metric)?);
        }
        if values.is_empty() {
            return None;
        }
        let stat = crate::eval::Stat::of(&values);
        Some((stat.mean, stat.ci95))
    }
}

/// The evaluation seed in `dir`'s summary.json, if it has one.
fn read_seed(dir: &Path) -> Option<u64> {
    let (_, summary) = crate::report::read_summary(dir).ok()?;
    summary["seed"].as_u64()
}

impl Row {
    /// The row's evaluation seeds, as its evaluations' summary.json files give them: each
    /// once, in row order (`—` for an evaluation without one), so a table's label of its
    /// episodes comes from the data, not from prose.
    pub fn seeds_cell(&self) -> String {
        let mut seen: Vec<String> = Vec::new();
        for s in &self.seeds {
            let text = s.map_or("—".to_string(), |s| s.to_string());
            if !seen.contains(&text) {
                seen.push(text);
            }
        }
        seen.join(", ")
    }
}

/// `fairness_carried` of `dir`'s summary.json, if it has one.
fn read_carried(dir: &Path) -> Option<(f64, f64, f64)> {
    let (_, summary) = crate::report::read_summary(dir).ok()?;
    crate::report::carried_fairness_in(&summary)
}

/// `LABEL=DIR[+DIR...]` as given on the command line (split at the last `=`, so a label may
/// hold one: `+ gamma = 0.99=runs/study/eval/ablation-gamma099-10k`).
pub fn parse_row(arg: &str) -> Result<(String, Vec<PathBuf>), String> {
    match arg.rsplit_once('=') {
        Some((label, dirs)) if !label.is_empty() && !dirs.is_empty() => Ok((
            label.to_string(),
            dirs.split('+').map(PathBuf::from).collect(),
        )),
        _ => Err(format!(
            "expected LABEL=EVAL_DIR[+EVAL_DIR...], got '{arg}'"
        )),
    }
}

/// Whether `dir` holds a finished evaluation.
pub fn is_evaluation(dir: &Path) -> bool {
    dir.join("episodes.csv").is_file()
}

fn cell(stat: Option<(f64, f64)>) -> String {
    match stat {
        Some((mean, ci)) if mean.abs() >= 100.0 => format!("{mean:.1} ± {ci:.1}"),
        Some((mean, ci)) if mean.abs() >= 1.0 => format!("{mean:.2} ± {ci:.2}"),
        Some((mean, ci)) => format!("{mean:.3} ± {ci:.3}"),
        None => "—".into(),
    }
}

/// The metrics of [`COLUMNS`] named in `names` (their `episodes.csv` names), in that order;
/// an unknown name is an error listing the known ones.
pub fn columns(names: &[String]) -> Result<Vec<(&'static str, &'static str)>, String> {
    names
        .iter()
        .map(|name| {
            COLUMNS
                .iter()
                .chain([&FAIRNESS_CARRIED])
                .find(|(n, _)| n == name)
                .copied()
                .ok_or_else(|| {
                    let known: Vec<&str> = COLUMNS
                        .iter()
                        .chain([&FAIRNESS_CARRIED])
                        .map(|(n, _)| *n)
                        .collect();
                    format!("unknown column '{name}' (known: {})", known.join(", "))
                })
        })
        .collect()
}

/// The markdown table of `rows` with every metric of [`COLUMNS`]; with
/// `versus_paper_exploration`, two more columns give each row's distance to the paper's
/// Exploration (energy ratio − 1, mean fairness difference: the paper's is a mean over the
/// episode, so like is compared with like).
pub fn markdown(rows: &[Row], versus_paper_exploration: bool) -> String {
    markdown_of(rows, &COLUMNS, versus_paper_exploration)
}

/// [`markdown`] with only the metrics `shown` (see [`columns`]); every table has each row's
/// episodes and evaluation seeds (from its summary.json files) in columns of their own.
pub fn markdown_of(
    rows: &[Row],
    shown: &[(&'static str, &'static str)],
    versus_paper_exploration: bool,
) -> String {
    let mut head: Vec<&str> = vec!["policy", "episodes", "eval seed"];
    head.extend(shown.iter().map(|(_, h)| *h));
    if versus_paper_exploration {
        head.extend(["energy vs paper's 19.88 kJ", "mean f̂ − paper's 0.9808"]);
    }
    let mut out = format!("| {} |\n", head.join(" | "));
    out.push_str(&format!("|{}\n", "---|".repeat(head.len())));
    for row in rows {
        let mut cells = vec![row.label.clone(), row.len().to_string(), row.seeds_cell()];
        cells.extend(shown.iter().map(|&(name, _)| match name {
            "fairness_carried" => match row.carried.as_slice() {
                [Some((value, low, high))] => format!("{value:.4} [{low:.4}, {high:.4}]"),
                _ => "—".into(),
            },
            _ => cell(row.stat(name)),
        }));
        if versus_paper_exploration {
            let (fairness, energy) = PAPER_EXPLORATION;
            cells.push(match row.stat("energy_kj") {
                Some((e, _)) => format!("{:+.0}%", 100.0 * (e / energy - 1.0)),
                None => "—".into(),
            });
            cells.push(match row.stat("mean_fairness") {
                Some((f, _)) => format!("{:+.4}", f - fairness),
                None => "—".into(),
            });
        }
        out.push_str(&format!("| {} |\n", cells.join(" | ")));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_pool_episodes_with_their_ci_and_the_distance_to_the_paper() {
        let dir = std::env::temp_dir().join(format!("swarmrl-table-{}", std::process::id()));
        let (a, b) = (dir.join("a"), dir.join("b"));
        for (d, rows) in [
            (&a, "1,10,0.5,0.4\n"),
            (&b, "2,14,0.48,0.3\n3,6,0.49,0.2\n"),
        ] {
            std::fs::create_dir_all(d).unwrap();
            let text = format!("episode,energy_kj,final_fairness,mean_fairness\n{rows}");
            std::fs::write(d.join("episodes.csv"), text).unwrap();
        }
        let row = Row::read("exploration, clip", &[a.clone(), b.clone()]).unwrap();
        assert_eq!(row.len(), 0, "no return column");
        // Energy 10, 14, 6: mean 10, s = 4, CI 1.96 · 4 / √3 = 4.526.
        let (mean, ci) = row.stat("energy_kj").unwrap();
        assert!((mean - 10.0).abs() < 1e-12 && (ci - 1.96 * 4.0 / 3f64.sqrt()).abs() < 1e-12);
        let table = markdown(&[row], true);
        let line = table.lines().nth(2).unwrap();
        // No return column, so 0 episodes counted; no summary.json, so no seed.
        assert!(line.starts_with(
            "| exploration, clip | 0 | — | — | 0.490 ± 0.011 | 0.300 ± 0.113 | 10.00 ± 4.53 |"
        ));
        // 10 / 19.88 − 1 = −50%; the mean f̂ (0.4 + 0.3 + 0.2) / 3 − 0.9808 = −0.6808, not the
        // final f̂'s 0.49 − 0.9808.
        assert!(line.ends_with("| -50% | -0.6808 |"), "{line}");
        assert_eq!(
            parse_row("x=a+b").unwrap(),
            ("x".into(), vec![PathBuf::from("a"), PathBuf::from("b")])
        );
        assert_eq!(parse_row("+ γ = 0.99=d").unwrap().0, "+ γ = 0.99");
        assert!(parse_row("nolabel").is_err());
        assert!(Row::read("x", &[dir.join("missing")]).is_err());
        // Chosen columns, in the order asked, after the episode count.
        let row = Row::read("b", std::slice::from_ref(&b)).unwrap();
        let shown = columns(&["energy_kj".into(), "final_fairness".into()]).unwrap();
        let table = markdown_of(&[row], &shown, false);
        assert_eq!(
            table.lines().next().unwrap(),
            "| policy | episodes | eval seed | energy (kJ) | final f̂ |"
        );
        assert!(table
            .lines()
            .nth(2)
            .unwrap()
            .starts_with("| b | 0 | — | 10.00 ± 7.84 |"));
        assert!(columns(&["fairness".into()])
            .unwrap_err()
            .contains("known: return"));
        // Fairness carried: from summary.json, for a row of one evaluation only.
        let summary = r#"{"seed": 7, "fairness_carried": {"value": 0.99036, "ci95_low": 0.97699, "ci95_high": 1.0}}"#;
        std::fs::write(a.join("summary.json"), summary).unwrap();
        std::fs::write(b.join("summary.json"), r#"{"seed": 0}"#).unwrap();
        let shown = columns(&["fairness_carried".into()]).unwrap();
        let one = Row::read("a", std::slice::from_ref(&a)).unwrap();
        let both = Row::read("ab", &[a.clone(), b.clone()]).unwrap();
        let table = markdown_of(&[one, both], &shown, false);
        let lines: Vec<&str> = table.lines().collect();
        // The seed column is each row's summary.json seeds, each once.
        assert_eq!(lines[2], "| a | 0 | 7 | 0.9904 [0.9770, 1.0000] |");
        assert_eq!(
            lines[3], "| ab | 0 | 7, 0 | — |",
            "carried fairness does not pool"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
