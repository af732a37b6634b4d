#!/usr/bin/env bash
# ./deploy/dense.sh [--work DIR] [--out DIR] [--train-episodes N] [--episodes N] [--seed S]
#
# Learning at the cost case (issue 41, part 5), unattended and resumable:
#   1. trains deploy/entity.toml at deploy/scale/dense.toml (M10 K100 N10 in the paper's
#      1500 m area), training seed 0, for N episodes (default 6400, under 30 min on a 2-core
#      machine) into WORK/entity-dense-s0; a finished run is skipped, an interrupted one
#      resumed. The transferred m3 policy cannot fly it: N = 10 subcarriers, not 3 (the entity
#      network's N is fixed);
#   2. exports it to docs/results/policies/entity-dense;
#   3. evaluates it, heuristic-loiter and heuristic-fair:0.7 at dense on the same episodes
#      (default 500 of evaluation seed 4242, the transfer's seed, used by no other scale);
#   4. copies the run's metrics and the evaluations into DIR (default docs/results/scale) and
#      writes DIR/dense.md with study-table.
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "dense.sh: error: $*" >&2; exit 2; }
work=runs/dense out=docs/results/scale total=6400 episodes=500 seed=4242
while [ $# -gt 0 ]; do
  case "$1" in
    --work) work="${2:?}"; shift 2 ;;
    --out) out="${2:?}"; shift 2 ;;
    --train-episodes) total="${2:?}"; shift 2 ;;
    --episodes) episodes="${2:?}"; shift 2 ;;
    --seed) seed="${2:?}"; shift 2 ;;
    -h|--help) sed -n 2,15p "$0"; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done
[[ "$total" =~ ^[0-9]+$ ]] && [ "$total" -ge 1 ] || die "--train-episodes must be a number ≥ 1"
[[ "$episodes" =~ ^[0-9]+$ ]] && [ "$episodes" -ge 1 ] || die "--episodes must be a number ≥ 1"
[[ "$seed" =~ ^[0-9]+$ ]] || die "--seed must be a number"

start=$(date +%s)
log() { echo "dense.sh [$(( $(date +%s) - start )) s]: $*" >&2; }
./deploy/setup-libtorch.sh
cargo build --release --locked -p learner -p actor -p experiments
bin=target/release
mkdir -p "$work/evals" "$out"

name=entity-dense-s0 run="$work/entity-dense-s0"
./deploy/train-or-resume.sh "$run" "$total" --config deploy/entity.toml \
  --config deploy/scale/dense.toml --seed 0
policy=docs/results/policies/entity-dense
[ -f "$policy/policy.json" ] || "$bin/export" --policy "$run" --out "$policy"

evaluate() { # name, policy
  local dir="$work/evals/$1-dense-$seed-$episodes" t0
  [ -f "$dir/summary.json" ] && return 0
  log "evaluating $1 at dense ($episodes episodes of seed $seed)"
  t0=$(date +%s)
  "$bin/eval" --policy "$2" --config deploy/entity.toml --config deploy/scale/dense.toml \
    --episodes "$episodes" --seed "$seed" --out "$dir" 2>>"$work/eval.log"
  log "$1 at dense: $(( $(date +%s) - t0 )) s"
}
evaluate entity-dense "$policy"
evaluate heuristic-loiter heuristic-loiter
evaluate heuristic-fair-0.7 heuristic-fair:0.7

mkdir -p "$out/runs/$name" "$out/evals"
cp "$run/metrics.csv" "$run/config.toml" "$out/runs/$name/"
rows=()
for e in entity-dense heuristic-loiter heuristic-fair-0.7; do
  mkdir -p "$out/evals/$e-dense-$seed-$episodes"
  cp "$work/evals/$e-dense-$seed-$episodes/summary.json" \
    "$work/evals/$e-dense-$seed-$episodes/episodes.csv" "$out/evals/$e-dense-$seed-$episodes/"
  rows+=(--row "$e=$out/evals/$e-dense-$seed-$episodes")
done
{
  echo "# Learning at dense: M10 K100 N10 in the paper's area"
  echo
  echo "Made by \`./deploy/dense.sh --train-episodes $total --episodes $episodes --seed $seed\`"
  echo "(issue 41, part 5): deploy/entity.toml trained at \`deploy/scale/dense.toml\` from scratch"
  echo "(training seed 0, $total episodes; its metrics in runs/$name), exported to"
  echo "\`docs/results/policies/entity-dense\`, beside the two heuristics on the same episodes."
  echo "Means with 95% intervals over the episodes."
  echo
  "$bin/study-table" "${rows[@]}" --columns return,final_fairness,energy_kj
} >"$out/dense.md"
log "done: $out/dense.md"
