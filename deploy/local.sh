#!/usr/bin/env bash
# ./deploy/local.sh N [learner args...]
#
# Trains on this machine with a learner and N actor processes over iceoryx2 shared memory:
# sets up libtorch if needed, builds release once, starts the learner (--spawn-actors 0) and
# N actors (their logs go to RUN_DIR/actor-<i>.log), forwards Ctrl-C / SIGTERM to the learner
# (which finishes or abandons the current update, writes a checkpoint and shuts the actors
# down), and exits with the learner's status.
#
# Default: the full paper run (deploy/default.toml: Table 1, 2000 episodes, MAHPPO-AM).
# Examples:
#   ./deploy/local.sh 2
#   ./deploy/local.sh 2 --algo hppo --seed 1 --out runs/hppo-1
#   ./deploy/local.sh 2 --resume runs/hppo-1 --episodes 4000
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "local.sh: error: $*" >&2; exit 2; }

[ $# -ge 1 ] || die "usage: ./deploy/local.sh N [learner args...] (N = number of actors)"
n="$1"; shift
[[ "$n" =~ ^[0-9]+$ ]] && [ "$n" -ge 1 ] || die "N must be a number of actors ≥ 1, got '$n'"
command -v cargo >/dev/null 2>&1 || die "cargo not found; install the Rust toolchain (https://rustup.rs)"
command -v setsid >/dev/null 2>&1 || die "setsid not found (Debian: apt-get install util-linux)"

# The arguments the script itself needs to know.
out="" service="" has_config="" resume=""
args=("$@")
for ((i = 0; i < ${#args[@]}; i++)); do
  case "${args[$i]}" in
    --out) out="${args[$((i + 1))]:-}" ;;
    --out=*) out="${args[$i]#--out=}" ;;
    --service) service="${args[$((i + 1))]:-}" ;;
    --service=*) service="${args[$i]#--service=}" ;;
    --config|--config=*) has_config=1 ;;
    --resume) resume="${args[$((i + 1))]:-}" ;;
    --resume=*) resume="${args[$i]#--resume=}" ;;
    --spawn-actors*|--transport*) die "local.sh starts the actors itself; do not pass ${args[$i]}" ;;
  esac
done

./deploy/setup-libtorch.sh
cargo build --release --locked -p learner -p actor

extra=()
if [ -z "$out" ]; then
  if [ -n "$resume" ]; then
    # The learner continues in the resumed run's directory.
    case "$resume" in
      */checkpoints/*) out="$(dirname "$(dirname "$resume")")" ;;
      *) out="$resume" ;;
    esac
  else
    out="runs/$(date -u +%Y%m%d-%H%M%S)"
    extra+=(--out "$out")
  fi
fi
if [ -z "$service" ]; then
  service="swarmrl-local-$$"
  extra+=(--service "$service")
fi
if [ -z "$has_config" ] && [ -z "$resume" ]; then
  extra+=(--config deploy/default.toml)
fi
mkdir -p "$out"

# Own process groups: a Ctrl-C reaches only this script, which forwards it once.
setsid ./target/release/learner --spawn-actors 0 --min-actors "$n" "${extra[@]}" "${args[@]}" &
learner=$!
trap 'echo "local.sh: stopping (the learner writes a checkpoint)" >&2; kill -INT "$learner" 2>/dev/null || true' INT TERM

# The learner writes RUN_DIR/config.toml before it opens the transport; actors read it.
for _ in $(seq 1 600); do
  [ -f "$out/config.toml" ] && break
  kill -0 "$learner" 2>/dev/null || break
  sleep 0.1
done
actors=()
if [ -f "$out/config.toml" ] && kill -0 "$learner" 2>/dev/null; then
  for ((id = 0; id < n; id++)); do
    setsid ./target/release/actor --id "$id" --service "$service" --config "$out/config.toml" \
      2>>"$out/actor-$id.log" &
    actors+=($!)
  done
  echo "local.sh: learner (pid $learner) and $n actors (logs: $out/actor-*.log); run directory $out" >&2
fi

status=0
while true; do
  wait "$learner" && status=0 || status=$?
  # A trapped signal interrupts `wait` (status > 128) while the learner still runs.
  kill -0 "$learner" 2>/dev/null || break
done

# The learner's shutdown stops the actors; give them a moment, then make sure.
for _ in $(seq 1 100); do
  alive=0
  for pid in "${actors[@]}"; do kill -0 "$pid" 2>/dev/null && alive=1; done
  [ "$alive" = 0 ] && break
  sleep 0.1
done
for pid in "${actors[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
wait 2>/dev/null || true
exit "$status"
