#!/usr/bin/env bash
# ./deploy/local.sh N [learner args...]
#
# Trains on this machine with a learner and N actor processes over iceoryx2 shared memory: sets
# up libtorch if needed, builds release once, and runs `learner --spawn-actors N`, the one
# launcher (it starts and supervises the actors, logs them to RUN_DIR/actor-<i>.log, restarts
# one that dies, and on Ctrl-C / SIGTERM finishes or abandons the current update, writes a
# checkpoint and shuts the actors down). Exits with the learner's status.
#
# Default: the full paper run (deploy/default.toml: Table 1, 2000 episodes, MAHPPO-AM).
# Examples:
#   ./deploy/local.sh 2
#   ./deploy/local.sh 2 --algo hppo --seed 1 --out runs/hppo-1
#   ./deploy/local.sh 2 --resume runs/hppo-1 --episodes 4000
# SWARMRL_PROFILE=dev builds and runs the debug binaries instead; SWARMRL_PROFILE=test runs
# the binaries the test build (`cargo test --workspace`) made, building nothing
# (deploy/readme-commands.sh uses it to check this script cheaply).
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "local.sh: error: $*" >&2; exit 2; }

[ $# -ge 1 ] || die "usage: ./deploy/local.sh N [learner args...] (N = number of actors)"
n="$1"; shift
[[ "$n" =~ ^[0-9]+$ ]] && [ "$n" -ge 1 ] || die "N must be a number of actors ≥ 1, got '$n'"
command -v cargo >/dev/null 2>&1 || die "cargo not found; install the Rust toolchain (https://rustup.rs)"

# The arguments the script itself needs to know.
service="" has_config="" resume="" features=()
for arg in "$@"; do
  case "$arg" in
    # Remote actors over zenoh beside the local ones: a build with the feature `remote`.
    --listen|--listen=*) features=(--features remote) ;;
    --service|--service=*) service=1 ;;
    --config|--config=*) has_config=1 ;;
    --resume|--resume=*) resume=1 ;;
    --spawn-actors*|--transport*) die "local.sh starts the actors itself; do not pass $arg" ;;
  esac
done

./deploy/setup-libtorch.sh
case "${SWARMRL_PROFILE:-release}" in
  release) cargo build --release --locked -p learner -p actor "${features[@]}"; bin=target/release ;;
  dev) cargo build --locked -p learner -p actor "${features[@]}"; bin=target/debug ;;
  test)
    bin=target/debug
    for b in learner actor; do
      [ -x "$bin/$b" ] || die "SWARMRL_PROFILE=test: $bin/$b not built; run cargo test --workspace first"
    done ;;
  *) die "SWARMRL_PROFILE must be release, dev or test, got '${SWARMRL_PROFILE}'" ;;
esac

extra=()
# A service of this run's own, so two runs on one machine never meet.
[ -n "$service" ] || extra+=(--service "swarmrl-local-$$")
# A resumed run keeps its own configuration (the checkpoint's).
[ -n "$has_config" ] || [ -n "$resume" ] || extra+=(--config deploy/default.toml)
exec "$bin/learner" --spawn-actors "$n" "${extra[@]}" "$@"
