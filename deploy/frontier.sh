#!/usr/bin/env bash
# ./deploy/frontier.sh [--work DIR] [--out DIR] [--episodes N]
#
# The return–fairness frontier (issue 31), unattended and resumable:
#   1. trains deploy/fast.toml, seed 0, with the fairness exponent β ∈ {2, 3, 4, 8} and with the
#      training hold-back margins 0.1 and 0.5 (β = 1 is the published policy
#      docs/results/policies/fast-s0); ~8 min each on a 2-core machine; finished runs are skipped,
#      interrupted ones resumed;
#   2. evaluates heuristic-fair at the margins 0.05 … 1.0 and heuristic-loiter, and every
#      learned policy with its own hold-back and at the evaluation margins below, on N episodes
#      (default 500) of evaluation seed 7, returns under eq. 32 (β = 1) for every point;
#   3. draws the frontier: report --frontier into DIR (default docs/results/frontier), with
#      frontier.png/.svg and report.md's table of which heuristic points are dominated.
# Runs and evaluations live in --work (default runs/frontier).
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "frontier.sh: error: $*" >&2; exit 2; }
work=runs/frontier out=docs/results/frontier episodes=500
while [ $# -gt 0 ]; do
  case "$1" in
    --work) work="${2:?}"; shift 2 ;;
    --out) out="${2:?}"; shift 2 ;;
    --episodes) episodes="${2:?}"; shift 2 ;;
    -h|--help) sed -n 2,16p "$0"; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done
[[ "$episodes" =~ ^[0-9]+$ ]] && [ "$episodes" -ge 1 ] || die "--episodes must be a number ≥ 1"

start=$(date +%s)
log() { echo "frontier.sh [$(( $(date +%s) - start )) s]: $*" >&2; }
./deploy/setup-libtorch.sh
cargo build --release --locked -p learner -p actor -p experiments
bin=target/release
mkdir -p "$work/evals" "$out"

# name, then the learner's --set overrides.
runs=(
  "beta2 env.fairness_exponent=2"
  "beta3 env.fairness_exponent=3"
  "beta4 env.fairness_exponent=4"
  "beta8 env.fairness_exponent=8"
  "trainhb0.1 mahppo.hold_back_margin=0.1"
  "trainhb0.5 mahppo.hold_back_margin=0.5"
)
finished() { # run dir → whether its metrics reached fast.toml's 32000 episodes
  [ -f "$1/metrics.csv" ] && tail -n 1 "$1/metrics.csv" | awk -F, '{ exit !($4 >= 32000) }'
}
for entry in "${runs[@]}"; do
  read -r name set <<<"$entry"
  dir="$work/$name"
  if finished "$dir"; then
    log "$name: already trained"
  elif ls "$dir"/checkpoints/update-* >/dev/null 2>&1; then
    log "$name: resuming"
    ./deploy/local.sh 2 --resume "$dir" >"$dir.out" 2>&1
  else
    log "$name: training (--set $set)"
    rm -rf "$dir"
    ./deploy/local.sh 2 --config deploy/fast.toml --seed 0 --set "$set" --out "$dir" >"$dir.out" 2>&1
  fi
done

evaluate() { # name, eval args...
  local name="$1"; shift
  local dir="$work/evals/$name"
  [ -f "$dir/summary.json" ] && return 0
  "$bin/eval" --episodes "$episodes" --seed 7 --out "$dir" "$@" 2>>"$work/evals/eval.log"
}
points=()
for p in heuristic-loiter heuristic-fair:0.05 heuristic-fair:0.1 heuristic-fair:0.2 \
         heuristic-fair:0.3 heuristic-fair:0.5 heuristic-fair:0.7 heuristic-fair:1.0; do
  evaluate "${p/:/-}" --policy "$p"
  points+=("$work/evals/${p/:/-}")
done
learned=("beta1 docs/results/policies/fast-s0")
for entry in "${runs[@]}"; do
  read -r name _ <<<"$entry"
  learned+=("$name $work/$name")
done
for entry in "${learned[@]}"; do
  read -r name policy <<<"$entry"
  log "evaluating $name"
  evaluate "$name-own" --policy "$policy"
  points+=("$work/evals/$name-own")
  for margin in 0.05 0.1 0.2 0.3 0.4 0.5 0.6 0.7 1.0; do
    evaluate "$name-hb$margin" --policy "$policy" --hold-back "$margin"
    points+=("$work/evals/$name-hb$margin")
  done
done
# The small files into DIR: every point's summary.json, every run's metrics.csv and config.
copied=()
for p in "${points[@]}"; do
  mkdir -p "$out/evals/$(basename "$p")"
  cp "$p/summary.json" "$out/evals/$(basename "$p")/"
  copied+=("$out/evals/$(basename "$p")")
done
for entry in "${runs[@]}"; do
  read -r name _ <<<"$entry"
  mkdir -p "$out/runs/$name"
  cp "$work/$name/metrics.csv" "$work/$name/config.toml" "$out/runs/$name/"
done
rm -rf "$out/report"
"$bin/report" --frontier "${copied[@]}" --out "$out/report"
log "done: $out/report/report.md, $out/report/frontier.png"
