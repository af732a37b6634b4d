#!/usr/bin/env bash
# ./deploy/transfer.sh [--work DIR] [--out DIR] [--episodes N] [--seed S] [--scales "m3 m10 ..."]
#
# Zero-shot transfer of a size-free policy (issue 41, part 6), unattended and resumable:
#   1. trains deploy/entity.toml at the paper's scenario (M3 K9 N3), training seed 0, into
#      WORK/entity-m3-s0 (~6 min on a 2-core machine), and at m10 from scratch into
#      WORK/entity-m10-s0 (19,200 episodes, ~22 min); a finished run is skipped, an
#      interrupted one resumed;
#   2. exports them to docs/results/policies/entity-m3 and entity-m10;
#   3. evaluates it without retraining at every scale of deploy/scale/ (default m3 m10 m30
#      m64), and heuristic-loiter and heuristic-fair:0.7 there, on N episodes (default 500) of
#      evaluation seed S (default 4242, used by no other published evaluation): the same
#      episodes for the three; and entity-m10 at m10;
#   4. copies the evaluations (summary.json, episodes.csv) and the run's metrics into DIR
#      (default docs/results/scale) and writes DIR/transfer.md with study-table, one table per
#      scale.
# Every evaluation layers the scale over deploy/entity.toml (--config entity.toml --config
# scale/mX.toml), so the scenario has the observation extras the policy was trained with.
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "transfer.sh: error: $*" >&2; exit 2; }
work=runs/transfer out=docs/results/scale episodes=500 seed=4242 scales="m3 m10 m30 m64"
while [ $# -gt 0 ]; do
  case "$1" in
    --work) work="${2:?}"; shift 2 ;;
    --out) out="${2:?}"; shift 2 ;;
    --episodes) episodes="${2:?}"; shift 2 ;;
    --seed) seed="${2:?}"; shift 2 ;;
    --scales) scales="${2:?}"; shift 2 ;;
    -h|--help) sed -n 2,19p "$0"; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done
[[ "$episodes" =~ ^[0-9]+$ ]] && [ "$episodes" -ge 1 ] || die "--episodes must be a number ≥ 1"
[[ "$seed" =~ ^[0-9]+$ ]] || die "--seed must be a number"
for s in $scales; do [ -f "deploy/scale/$s.toml" ] || die "--scales: no deploy/scale/$s.toml"; done

start=$(date +%s)
log() { echo "transfer.sh [$(( $(date +%s) - start )) s]: $*" >&2; }
./deploy/setup-libtorch.sh
cargo build --release --locked -p learner -p actor -p experiments
bin=target/release
mkdir -p "$work/evals" "$out"

# name, scale, episodes (E_p): the policy trained at m3 only, and one trained at m10 from
# scratch in under 30 minutes (19,200 episodes: fewer than m3's 32,000, each update costing
# about 8× more there).
trainings=("entity-m3-s0 m3 32000" "entity-m10-s0 m10 19200")
for entry in "${trainings[@]}"; do
  read -r name scale total <<<"$entry"
  run="$work/$name"
  ./deploy/train-or-resume.sh "$run" "$total" --config deploy/entity.toml \
    --config "deploy/scale/$scale.toml" --seed 0
  policy="docs/results/policies/${name%-s0}"
  [ -f "$policy/policy.json" ] || "$bin/export" --policy "$run" --out "$policy"
done

evaluate() { # name, policy, scale
  local dir="$work/evals/$1-$3-$seed-$episodes" t0
  [ -f "$dir/summary.json" ] && return 0
  log "evaluating $1 at $3 ($episodes episodes of seed $seed)"
  t0=$(date +%s)
  "$bin/eval" --policy "$2" --config deploy/entity.toml --config "deploy/scale/$3.toml" \
    --episodes "$episodes" --seed "$seed" --out "$dir" 2>>"$work/eval.log"
  log "$1 at $3: $(( $(date +%s) - t0 )) s"
}
for s in $scales; do
  evaluate entity docs/results/policies/entity-m3 "$s"
  evaluate heuristic-loiter heuristic-loiter "$s"
  evaluate heuristic-fair-0.7 heuristic-fair:0.7 "$s"
done
evaluate entity-m10 docs/results/policies/entity-m10 m10

mkdir -p "$out/evals"
for entry in "${trainings[@]}"; do
  read -r name _ <<<"$entry"
  mkdir -p "$out/runs/$name"
  cp "$work/$name/metrics.csv" "$work/$name/config.toml" "$out/runs/$name/"
done
copy() { # evaluation name → its copy in DIR
  mkdir -p "$out/evals/$1"
  cp "$work/evals/$1/summary.json" "$work/evals/$1/episodes.csv" "$out/evals/$1/"
  echo "$out/evals/$1"
}
{
  echo "# Zero-shot transfer: an entity policy trained at m3 only"
  echo
  echo "Made by \`./deploy/transfer.sh --episodes $episodes --seed $seed\` (issue 41): the policy"
  echo "\`docs/results/policies/entity-m3\` (deploy/entity.toml at the paper's scenario, training"
  echo "seed 0) evaluated without retraining at each scale of \`deploy/scale/\`, beside the two"
  echo "heuristics on the same episodes, and at m10 beside \`entity-m10\`, trained there from"
  echo "scratch. Means with 95% intervals over the episodes."
  for s in $scales; do
    rows=()
    for name in entity heuristic-loiter heuristic-fair-0.7; do
      rows+=(--row "$name=$(copy "$name-$s-$seed-$episodes")")
    done
    [ "$s" = m10 ] && rows+=(--row "entity-m10 (trained at m10)=$(copy "entity-m10-m10-$seed-$episodes")")
    echo
    echo "## $s"
    echo
    "$bin/study-table" "${rows[@]}" --columns return,final_fairness,energy_kj
  done
} >"$out/transfer.md"
log "done: $out/transfer.md"
