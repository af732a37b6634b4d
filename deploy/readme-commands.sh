#!/usr/bin/env bash
# Runs every command of the README in a cheap form: the same binaries and scripts, those of the
# test build that `cargo test --workspace` made (target/debug; building nothing here, since a
# `cargo run -p X` would resolve X's features apart from the workspace's and rebuild much of
# the tree), on a tiny run (2 updates of 128 transitions, small networks, 16-slot episodes), so
# a README command that stops working fails CI. `cargo run --release -p X --bin B -- ARGS` in
# the README is `target/debug/B ARGS` here. Called by deploy/test.sh after the tests; takes
# about a minute.
set -euo pipefail
cd "$(dirname "$0")/.."

work="$(mktemp -d "${TMPDIR:-/tmp}/swarmrl-readme.XXXXXX")"
trap 'rm -rf "$work"' EXIT
log="$work/commands.log"
start=$(date +%s)
step() { # description, command...
  local what="$1"; shift
  echo "readme-commands [$(( $(date +%s) - start )) s]: $what" >&2
  if ! "$@" >>"$log" 2>&1; then
    echo "readme-commands: FAILED: $*" >&2
    tail -n 40 "$log" >&2
    exit 1
  fi
}
expect_updates() { # run dir, updates
  local got
  got="$(tail -n 1 "$1/metrics.csv" | cut -d, -f1)"
  [ "$got" = "$2" ] || { echo "readme-commands: $1 ended at update '$got', expected $2" >&2; exit 1; }
}

cat >"$work/tiny.toml" <<'TOML'
[env]
slots_per_episode = 16

[mahppo]
actor_trunk = [32, 32]
branch_width = 16
critic_hidden = [32]
buffer_size = 128
minibatch_size = 64
reuse = 2
episodes = 16

[run]
envs_per_actor = 2
fragment_steps = 16
TOML

bin="$PWD/target/debug"
for b in learner actor eval report study-table export; do
  [ -x "$bin/$b" ] || { echo "readme-commands: $bin/$b not built; run cargo test --workspace first" >&2; exit 1; }
done
export SWARMRL_PROFILE=test
# ./deploy/local.sh 2 [--algo hppo --seed 1 --out DIR]; then --resume DIR --episodes (more).
step "local.sh 2 --algo hppo --seed 1 --out" \
  ./deploy/local.sh 2 --config "$work/tiny.toml" --algo hppo --seed 1 --out "$work/hppo-1"
expect_updates "$work/hppo-1" 2
step "local.sh 2 --resume --episodes" ./deploy/local.sh 2 --resume "$work/hppo-1" --episodes 32
expect_updates "$work/hppo-1" 4
# ./deploy/local.sh 2 --config deploy/fast.toml, made tiny: its file, with the evaluation during
# training after every update (the eval_* columns filled).
step "local.sh 2 --config deploy/fast.toml" \
  ./deploy/local.sh 2 --config deploy/fast.toml --out "$work/fast" --episodes 16 \
  --set env.slots_per_episode=16 --set mahppo.buffer_size=128 --set mahppo.minibatch_size=64 \
  --set run.envs_per_actor=2 --set run.fragment_steps=16 --set run.eval_every_updates=1 \
  --set run.eval_episodes=2
expect_updates "$work/fast" 2
tail -n 1 "$work/fast/metrics.csv" | awk -F, '$(NF - 4) == "NaN" { exit 1 }' \
  || { echo "readme-commands: deploy/fast.toml's run has no evaluation during training" >&2; exit 1; }
# local.sh 2 --listen ENDPOINT: remote actors may join (none do here; loopback only).
port="$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
step "local.sh 2 --listen" \
  ./deploy/local.sh 2 --config "$work/tiny.toml" --out "$work/listen" --listen "tcp/127.0.0.1:$port"
expect_updates "$work/listen" 2
[ -s "$work/listen/token" ] || { echo "readme-commands: local.sh --listen made no token" >&2; exit 1; }
# local.sh 2 --listen tls/... --tls: the same over TLS, with the learner's certificate made.
step "local.sh 2 --listen tls/... --tls" \
  ./deploy/local.sh 2 --config "$work/tiny.toml" --out "$work/listen-tls" --listen "tls/127.0.0.1:$port" --tls
expect_updates "$work/listen-tls" 2
for f in token learner-cert.pem learner-key.pem; do
  [ -s "$work/listen-tls/$f" ] || { echo "readme-commands: local.sh --tls made no $f" >&2; exit 1; }
done

# cargo run -p learner -- --help / --config / --resume / --transport inproc --spawn-actors 2.
step "cargo run -p learner -- --help" "$bin/learner" --help
step "cargo run -p learner -- --config" \
  "$bin/learner" --config "$work/tiny.toml" --out "$work/run" \
  --service "swarmrl-readme-$$"
expect_updates "$work/run" 2
step "cargo run -p learner -- --resume" \
  "$bin/learner" --resume "$work/run" --episodes 32 --service "swarmrl-readme-$$"
expect_updates "$work/run" 4
step "cargo run -p learner -- --transport inproc --spawn-actors 2" \
  "$bin/learner" --transport inproc --spawn-actors 2 \
  --config "$work/tiny.toml" --out "$work/inproc"
expect_updates "$work/inproc" 2

# --set overrides, the default run name and the newest run (ls -td runs/*/ | head -n 1).
step "cargo run -p learner -- --set" \
  "$bin/learner" --transport inproc --spawn-actors 1 \
  --config "$work/tiny.toml" --set mahppo.learning_rate=3e-4 --set env.num_users=12 \
  --out "$work/set"
grep -qx "num_users = 12" "$work/set/config.toml" && grep -qx "learning_rate = 0.0003" "$work/set/config.toml" \
  || { echo "readme-commands: --set did not reach $work/set/config.toml" >&2; exit 1; }
learner_bin="$bin/learner"
mkdir -p "$work/names"
step "learner without --out (runs/<algo>-s<seed>-<time>)" \
  bash -c 'cd "$1" && "$2" --transport inproc --spawn-actors 1 --config "$3" --algo hppo --seed 3' \
  _ "$work/names" "$learner_bin" "$work/tiny.toml"
newest="$(cd "$work/names" && ls -td runs/*/ | head -n 1)"
[[ "$newest" =~ ^runs/hppo-s3-[0-9]{8}-[0-9]{6}/$ ]] \
  || { echo "readme-commands: the default run directory is '$newest'" >&2; exit 1; }

# The Results section: eval (a run, a baseline with --slots) and report.
step "cargo run -p experiments --bin eval -- --policy RUN" \
  "$bin/eval" --policy "$work/run" --episodes 2 --seed 0 \
  --out "$work/evals/mine"
step "cargo run -p experiments --bin eval -- --policy heuristic --slots" \
  "$bin/eval" --policy heuristic --episodes 2 \
  --out "$work/evals/heuristic" --slots 40
step "cargo run -p experiments --bin eval -- --policy heuristic-loiter" \
  "$bin/eval" --policy heuristic-loiter --episodes 2 \
  --out "$work/evals/loiter"
# The learning study's table and script (the study itself is hours: only its help here).
step "cargo run -p experiments --bin study-table" \
  "$bin/study-table" \
  --row "heuristic=$work/evals/heuristic" --row "loiter, pooled=$work/evals/loiter+$work/evals/heuristic" \
  --out "$work/study.md"
grep -q "loiter, pooled" "$work/study.md" || { echo "readme-commands: no study table" >&2; exit 1; }
# docs/results/README.md is what the committed evaluations give (its tables regenerated).
step "deploy/results.sh --check" ./deploy/results.sh --check --bin "$bin"
step "deploy/study.sh --help" ./deploy/study.sh --help
step "deploy/finetune.sh --help" ./deploy/finetune.sh --help
step "deploy/remote-e2e.sh --help" ./deploy/remote-e2e.sh --help
step "deploy/remote-actors.sh --help" ./deploy/remote-actors.sh --help
step "cargo run -p experiments --bin report" \
  "$bin/report" --runs "$work/run" "$work/hppo-1" \
  --evals "$work/evals/mine" "$work/evals/heuristic" --out "$work/report"
[ -s "$work/report/report.md" ] || { echo "readme-commands: no report.md" >&2; exit 1; }
# Export, and the Python side: TensorBoard's reader and python/README.md's PyTorch snippet.
step "cargo run -p experiments --bin export" \
  "$bin/export" --policy "$work/run" --out "$work/policy"
python_bin="$(./deploy/python-env.sh)"
step "tests/python/check_run.py (tensorboard, the PyTorch snippet)" \
  "$python_bin" tests/python/check_run.py "$work/run" "$work/policy" python/README.md
echo "readme-commands: every README command ran" >&2
