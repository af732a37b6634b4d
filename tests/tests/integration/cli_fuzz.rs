//! Issue 15's fuzz-style test of the command lines: every binary (`learner`, `actor`, `eval`,
//! `report`, `study-table`, `export`) run with random flags and hostile values is either refused with a
//! message (exit 1, or clap's usage error 2), finishes (exit 0), or is still working when the
//! test stops it; never a panic (exit 101, "panicked at") or a death by signal.
//!
//! The cases come from a fixed seed (the same on every machine). Every process runs in a
//! scratch directory, and every path it may write to lies inside it. Each case is a process
//! that loads libtorch (0.3–0.5 s before `main`), so the case counts are what this costs:
//! 160 command lines, about a minute of the test run on 2 cores.

use std::path::PathBuf;
use std::process::Stdio;
use std::time::{Duration, Instant};

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestRunner};

use crate::common::command;

/// A run that finishes in a second or two.
const TINY: &str = "[env]\nslots_per_episode = 10\n\
[mahppo]\nactor_trunk = [16]\nbranch_width = 8\ncritic_hidden = [16]\nbuffer_size = 40\n\
minibatch_size = 20\nreuse = 1\nepisodes = 8\n\
[run]\nenvs_per_actor = 2\nfragment_steps = 10\ncheckpoint_every = 1\nheartbeat_ms = 100\n\
no_actor_timeout_s = 2\nno_learner_timeout_s = 2\nlearner_threads = 1\n";

/// How long a process may run before the test stops it (it started: that is a pass).
const LIMIT: Duration = Duration::from_secs(3);
/// How long a command still running at [`LIMIT`] may take to exit after SIGTERM.
const STOP_LIMIT: Duration = Duration::from_secs(30);

struct Scratch {
    dir: PathBuf,
}

impl Scratch {
    /// A directory with a tiny config, a garbage file, a trained tiny run (its run dir and
    /// checkpoint) and an evaluation of it.
    fn new(name: &str) -> Self {
        // One per binary: the tests run in parallel in one process.
        let dir =
            std::env::temp_dir().join(format!("swarmrl-cli-fuzz-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("tiny.toml"), TINY).unwrap();
        std::fs::write(
            dir.join("garbage.toml"),
            "[env\nnum_users = = 3\n\u{0}\u{7f}",
        )
        .unwrap();
        let s = Self { dir };
        let out = command("learner")
            .current_dir(&s.dir)
            .args(["--transport", "inproc", "--spawn-actors", "1"])
            .args(["--config", "tiny.toml", "--out", "run"])
            .env("RUST_LOG", "off")
            .stdin(Stdio::null())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let out = command("eval")
            .current_dir(&s.dir)
            .args([
                "--policy",
                "random",
                "--episodes",
                "2",
                "--out",
                "evaluated",
            ])
            .env("RUST_LOG", "off")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        s
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Numbers: mostly ones that parse (small, large, the largest u64), some that break parsers.
fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        3 => (0u64..6).prop_map(|v| v.to_string()),
        2 => (0u64..100_000).prop_map(|v| v.to_string()),
        1 => Just("4294967296".to_string()),
        1 => Just("18446744073709551615".to_string()),
        1 => prop_oneof![
            Just("-1".to_string()),
            Just("18446744073709551616".to_string()),
            Just("1e9".to_string()),
            Just("nan".to_string()),
            Just(String::new()),
        ],
    ]
}

/// Paths inside the scratch directory (relative to it: the processes run there), existing
/// and not, of every kind.
fn path() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("tiny.toml".to_string()),
        Just("garbage.toml".to_string()),
        Just("missing.toml".to_string()),
        Just("run".to_string()),
        Just("run/checkpoints".to_string()),
        Just("run/config.toml".to_string()),
        Just("run/metrics.csv".to_string()),
        Just("evaluated".to_string()),
        Just("new-dir/deeper".to_string()),
        Just(".".to_string()),
        Just(String::new()),
        "[a-z]{1,8}".prop_map(|s| format!("fresh-{s}")),
    ]
}

/// Names and free text.
fn word() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("mahppo".to_string()),
        Just("hppo".to_string()),
        Just("exploration".to_string()),
        Just("random".to_string()),
        Just("heuristic".to_string()),
        Just("heuristic-loiter".to_string()),
        Just("iceoryx2".to_string()),
        Just("inproc".to_string()),
        Just("a=b+c".to_string()),
        Just("=".to_string()),
        Just("x/../..".to_string()),
        Just("ünï\u{1F642}".to_string()),
        Just("x".repeat(300)),
        "[ -~]{0,16}",
    ]
}

#[derive(Debug, Clone, Copy)]
enum Kind {
    Number,
    Path,
    Word,
    /// One of these names (or now and then any word).
    Choice(&'static [&'static str]),
    Flag,
    /// A `--set` override: a key of the run file (or a wrong one) and a value of any kind.
    Override,
}

/// `KEY=VALUE` overrides: real and wrong keys, every kind of value, and malformed ones.
fn override_arg() -> impl Strategy<Value = String> {
    let key = prop_oneof![
        Just("env.num_users"),
        Just("env.slots_per_episode"),
        Just("env.p_max_w"),
        Just("mahppo.learning_rate"),
        Just("mahppo.buffer_size"),
        Just("mahppo.actor_trunk"),
        Just("mahppo.azimuth"),
        Just("run.envs_per_actor"),
        Just("run.fragment_steps"),
        Just("env"),
        Just("env.num_users.deeper"),
        Just("nope.nothing"),
        Just(".."),
        Just(""),
    ];
    let value = prop_oneof![
        number(),
        word(),
        Just("[16, 16]".to_string()),
        Just("[0]".to_string()),
        Just("{ a = 1 }".to_string()),
        Just("circular".to_string()),
        Just("\"unterminated".to_string()),
    ];
    prop_oneof![
        10 => (key, value).prop_map(|(k, v)| format!("{k}={v}")),
        1 => word(),
    ]
}

fn value(kind: Kind) -> BoxedStrategy<Option<String>> {
    match kind {
        Kind::Number => number().prop_map(Some).boxed(),
        Kind::Path => path().prop_map(Some).boxed(),
        Kind::Word => word().prop_map(Some).boxed(),
        Kind::Choice(names) => prop::sample::select(names)
            .prop_map(|n| Some(n.to_string()))
            .boxed(),
        Kind::Flag => Just(None).boxed(),
        Kind::Override => override_arg().prop_map(Some).boxed(),
    }
}

/// A value of `kind`, or now and then (1 in 8) of any kind.
fn value_for(kind: Kind) -> BoxedStrategy<Option<String>> {
    prop_oneof![
        11 => value(kind),
        1 => prop_oneof![value(Kind::Number), value(Kind::Path), value(Kind::Word)],
    ]
    .boxed()
}

/// A command line: each of `required` (most of the time) and a random subset of `optional`,
/// in random order, each with a value of its kind, and now and then a stray argument.
fn command_line(
    required: &'static [(&'static str, Kind)],
    optional: &'static [(&'static str, Kind)],
) -> BoxedStrategy<Vec<String>> {
    let flag = |(name, kind): (&'static str, Kind)| {
        value_for(kind).prop_map(move |v| {
            let mut args = vec![name.to_string()];
            args.extend(v);
            args
        })
    };
    let required: Vec<_> = required
        .iter()
        .map(|&f| prop::option::weighted(0.9, flag(f)))
        .collect();
    let chosen = prop::sample::subsequence(optional.to_vec(), 0..=optional.len())
        .prop_flat_map(move |fs| fs.into_iter().map(flag).collect::<Vec<_>>());
    (required, chosen, prop::option::weighted(0.05, word()))
        .prop_flat_map(|(required, chosen, stray)| {
            let parts: Vec<Vec<String>> = required.into_iter().flatten().chain(chosen).collect();
            Just(parts).prop_shuffle().prop_map(move |parts| {
                let mut args: Vec<String> = parts.into_iter().flatten().collect();
                args.extend(stray.clone());
                args
            })
        })
        .boxed()
}

const NONE: &[(&str, Kind)] = &[];
const LEARNER: &[(&str, Kind)] = &[
    ("--config", Kind::Path),
    ("--algo", Kind::Choice(&["mahppo", "hppo", "exploration"])),
    ("--out", Kind::Path),
    ("--resume", Kind::Path),
    ("--spawn-actors", Kind::Number),
    ("--transport", Kind::Choice(&["iceoryx2", "inproc"])),
    ("--episodes", Kind::Number),
    ("--seed", Kind::Number),
    ("--threads", Kind::Number),
    ("--max-policy-lag", Kind::Number),
    ("--min-actors", Kind::Number),
    ("--service", Kind::Word),
    ("--set", Kind::Override),
    ("--set", Kind::Override),
    ("--no-tensorboard", Kind::Flag),
];
const ACTOR_REQUIRED: &[(&str, Kind)] = &[("--id", Kind::Number), ("--service", Kind::Word)];
const ACTOR: &[(&str, Kind)] = &[
    ("--config", Kind::Path),
    ("--envs", Kind::Number),
    ("--seed", Kind::Number),
];
const POLICIES: &[&str] = &[
    "exploration",
    "random",
    "heuristic",
    "heuristic-loiter",
    "run",
    "run/checkpoints",
    "tiny.toml",
    "missing",
];
const EVAL_REQUIRED: &[(&str, Kind)] =
    &[("--policy", Kind::Choice(POLICIES)), ("--out", Kind::Path)];
const EVAL: &[(&str, Kind)] = &[
    ("--episodes", Kind::Number),
    ("--seed", Kind::Number),
    ("--config", Kind::Path),
    ("--slots", Kind::Number),
    ("--stochastic", Kind::Flag),
];
const REPORT: &[(&str, Kind)] = &[
    ("--runs", Kind::Path),
    ("--evals", Kind::Path),
    ("--out", Kind::Path),
    ("--notes", Kind::Path),
];
const ROWS: &[&str] = &[
    "label=evaluated",
    "two=evaluated+evaluated",
    "a=b=evaluated",
    "run=run",
    "=evaluated",
    "none=",
    "missing=nowhere",
    "plain",
];
const STUDY_TABLE_REQUIRED: &[(&str, Kind)] = &[("--row", Kind::Choice(ROWS))];
const STUDY_TABLE: &[(&str, Kind)] = &[
    ("--row", Kind::Choice(ROWS)),
    ("--versus-paper-exploration", Kind::Flag),
    ("--out", Kind::Path),
];

/// What one run came to.
#[derive(Debug)]
enum Outcome {
    Exited(i32),
    /// Still working at [`LIMIT`] (a learner or an actor that accepted its command line and
    /// started), then stopped by the test's SIGTERM; `stopped` is whether it exited within
    /// [`STOP_LIMIT`] of it (otherwise it was SIGKILLed, and the case fails).
    Working {
        stopped: bool,
    },
    Signalled(#[allow(dead_code)] i32),
}

fn run(scratch: &Scratch, name: &str, args: &[String]) -> (Outcome, String) {
    use std::os::unix::process::ExitStatusExt;
    let mut command = command(name);
    command
        .current_dir(&scratch.dir)
        .args(args)
        .env("RUST_LOG", "warn")
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = command.spawn().unwrap();
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break Some(status);
        }
        if start.elapsed() > LIMIT {
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let outcome = match status {
        None => {
            // SIGTERM first (the binaries checkpoint and stop their actors), then SIGKILL.
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            // A learner in an update abandons it at the next minibatch step, then
            // checkpoints and exits. (It used to finish the update first: the paper's
            // networks in a debug build beside other tests on 2 cores took over 30 s on CI.)
            let deadline = Instant::now() + STOP_LIMIT;
            let mut stopped = false;
            while Instant::now() < deadline {
                if child.try_wait().unwrap().is_some() {
                    stopped = true;
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
            Outcome::Working { stopped }
        }
        Some(s) => match (s.code(), s.signal()) {
            (Some(code), _) => Outcome::Exited(code),
            (None, Some(signal)) => Outcome::Signalled(signal),
            (None, None) => unreachable!("an exit status is a code or a signal"),
        },
    };
    let mut err = String::new();
    if let Some(mut stderr) = child.stderr.take() {
        use std::io::Read;
        let _ = stderr.read_to_string(&mut err);
    }
    (outcome, err)
}

/// Whether a command line may still be running at [`LIMIT`]: only for the binaries that
/// legitimately run long once they accept it (the learner trains, an actor waits for its
/// learner, eval plays up to 2⁶⁴ episodes); report, study-table and export finish on their
/// own in well under it, so one still running is a failure.
#[derive(Debug, Clone, Copy, PartialEq)]
enum AtLimit {
    Started,
    Failure,
}

fn fuzz(
    name: &'static str,
    required: &'static [(&'static str, Kind)],
    optional: &'static [(&'static str, Kind)],
    cases: u32,
    at_limit: AtLimit,
) {
    let scratch = Scratch::new(name);
    let mut runner = TestRunner::new(Config {
        cases,
        rng_seed: RngSeed::Fixed(15),
        failure_persistence: None,
        // Each case is a process: shrinking would re-run dozens.
        max_shrink_iters: 0,
        ..Config::default()
    });
    let seen = std::cell::RefCell::new([0usize; 4]);
    let result = runner.run(&command_line(required, optional), |args| {
        let (outcome, err) = run(&scratch, name, &args);
        if std::env::var_os("SWARMRL_FUZZ_VERBOSE").is_some() {
            let last = err
                .lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("");
            eprintln!("{name} {} → {outcome:?}: {last}", args.join(" "));
        }
        let panicked = err.contains("panicked at");
        let fine = match outcome {
            Outcome::Exited(0..=2) => true,
            // Counted apart below; it must also stop when asked.
            Outcome::Working { stopped } => at_limit == AtLimit::Started && stopped,
            _ => false,
        };
        let slot = match outcome {
            Outcome::Exited(code @ 0..=2) => code as usize,
            _ => 3,
        };
        seen.borrow_mut()[slot] += 1;
        prop_assert!(
            fine && !panicked,
            "`{name} {}` ended {outcome:?}:\n{err}",
            args.join(" ")
        );
        // A refusal says something.
        if let Outcome::Exited(1 | 2) = outcome {
            prop_assert!(
                !err.trim().is_empty(),
                "`{name} {}`: silent refusal",
                args.join(" ")
            );
        }
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    let seen = seen.into_inner();
    // The generator reaches both sides: some command lines are accepted, some refused.
    eprintln!(
        "{name}: {cases} command lines; exit 0: {}, 1: {}, 2: {}, still running at {LIMIT:?} \
         and stopped by SIGTERM: {}",
        seen[0], seen[1], seen[2], seen[3]
    );
    assert!(seen[1] + seen[2] > 0, "{name}: nothing was refused");
}

#[test]
fn learner_command_lines_start_or_are_refused_never_panic() {
    fuzz("learner", NONE, LEARNER, 48, AtLimit::Started);
}

#[test]
fn actor_command_lines_start_or_are_refused_never_panic() {
    fuzz("actor", ACTOR_REQUIRED, ACTOR, 24, AtLimit::Started);
}

#[test]
fn eval_command_lines_start_or_are_refused_never_panic() {
    fuzz("eval", EVAL_REQUIRED, EVAL, 32, AtLimit::Started);
}

#[test]
fn report_and_study_table_command_lines_are_refused_or_run_never_panic() {
    fuzz("report", NONE, REPORT, 20, AtLimit::Failure);
    fuzz(
        "study-table",
        STUDY_TABLE_REQUIRED,
        STUDY_TABLE,
        20,
        AtLimit::Failure,
    );
}

const EXPORT: &[(&str, Kind)] = &[("--policy", Kind::Path), ("--out", Kind::Path)];

#[test]
fn export_command_lines_export_or_are_refused_never_panic() {
    fuzz("export", NONE, EXPORT, 16, AtLimit::Failure);
}
