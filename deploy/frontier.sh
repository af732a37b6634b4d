#!/usr/bin/env bash
# ./deploy/frontier.sh [--work DIR] [--out DIR] [--episodes N] [--only NAMES] [--train-only] [--middle-only]
#
# The return–fairness frontier (issue 31), unattended and resumable:
#   1. trains deploy/fast.toml, seed 0, with the fairness exponent β ∈ {2, 3, 4, 8} and with the
#      training hold-back margins 0.1, 0.3, 0.4 and 0.5, and β = 4 with seeds 1 and 2 (β = 1 is the published policy
#      docs/results/policies/fast-s0); ~8 min each on a 2-core machine; finished runs are skipped,
#      interrupted ones resumed;
#   2. evaluates heuristic-fair at the margins 0.05 … 1.0 and heuristic-loiter, and every
#      learned policy with its own hold-back and at the evaluation margins below, on N episodes
#      (default 500) of evaluation seed 7, returns under eq. 32 (β = 1) for every point;
#   3. draws the frontier: report --frontier into DIR (default docs/results/frontier), with
#      frontier.png/.svg and report.md's table of which heuristic points are dominated;
#   4. the middle (issue 40): the training hold-backs 0.3 and 0.4 and β = 4 seeds 1 and 2
#      (trained in step 1), and the policies of fairness 0.80–0.85, on 2000 episodes of
#      evaluation seed 2027, into DIR/middle/ (its own report, figure and table).
# Runs and evaluations live in --work (default runs/frontier). --only NAME,NAME trains only
# those runs; --train-only stops after training; --middle-only runs step 4 alone.
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "frontier.sh: error: $*" >&2; exit 2; }
work=runs/frontier out=docs/results/frontier episodes=500 train_only="" only="" middle_only=""
while [ $# -gt 0 ]; do
  case "$1" in
    --work) work="${2:?}"; shift 2 ;;
    --out) out="${2:?}"; shift 2 ;;
    --episodes) episodes="${2:?}"; shift 2 ;;
    --train-only) train_only=1; shift ;;
    --only) only=",${2:?},"; shift 2 ;;
    --middle-only) middle_only=1; shift ;;
    -h|--help) sed -n 2,21p "$0"; exit 0 ;;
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

# 4. The middle (issue 40), on episodes no earlier point used: 2000 of evaluation seed 2027
# (the 500 of seed 7 left heuristic-fair:0.5 undominated with intervals overlapping by 0.21).
# The set was fixed before any of it was evaluated: heuristic-fair at 0.3, 0.5 and 0.7; every
# policy that can reach fairness 0.80–0.85 (β = 1, β = 4 with three seeds, the training
# hold-backs 0.3, 0.4 and 0.5) at the evaluation hold-backs 0.4, 0.5, 0.6 and 0.7, and each
# training hold-back at its own margin. β = 1, β = 4 seed 0 and trainhb0.5 are the published
# policies; the rest are the runs above.
middle() {
  local dir="$work/middle" mout="$out/middle" name policy margin p
  local middle_episodes=2000 middle_seed=2027
  mkdir -p "$dir"
  local points=()
  mid_eval() { # name, eval args...
    local name="$1"; shift
    [ -f "$dir/$name/summary.json" ] || {
      log "middle: evaluating $name"
      "$bin/eval" --episodes "$middle_episodes" --seed "$middle_seed" --out "$dir/$name" "$@" \
        2>>"$dir/eval.log"
    }
    points+=("$dir/$name")
  }
  for p in heuristic-fair:0.3 heuristic-fair:0.5 heuristic-fair:0.7; do
    mid_eval "${p/:/-}" --policy "$p"
  done
  local learned=(
    "beta1 docs/results/policies/fast-s0"
    "beta4 docs/results/policies/frontier-beta4"
    "beta4-s1 $work/beta4-s1"
    "beta4-s2 $work/beta4-s2"
    "trainhb0.3 $work/trainhb0.3"
    "trainhb0.4 $work/trainhb0.4"
    "trainhb0.5 docs/results/policies/frontier-trainhb0.5"
  )
  for entry in "${learned[@]}"; do
    read -r name policy <<<"$entry"
    [[ "$name" == trainhb* ]] && mid_eval "$name-own" --policy "$policy"
    for margin in 0.4 0.5 0.6 0.7; do
      mid_eval "$name-hb$margin" --policy "$policy" --hold-back "$margin"
    done
  done
  rm -rf "$mout"
  mkdir -p "$mout/evals"
  local copied=()
  for p in "${points[@]}"; do
    mkdir -p "$mout/evals/$(basename "$p")"
    cp "$p/summary.json" "$p/episodes.csv" "$mout/evals/$(basename "$p")/"
    copied+=("$mout/evals/$(basename "$p")")
  done
  "$bin/report" --frontier "${copied[@]}" --out "$mout/report"
  # The middle's runs: their metrics and configurations beside the others', their policies
  # exported beside the published ones.
  for name in trainhb0.3 trainhb0.4 beta4-s1 beta4-s2; do
    mkdir -p "$out/runs/$name"
    cp "$work/$name/metrics.csv" "$work/$name/config.toml" "$out/runs/$name/"
    [ -f "docs/results/policies/frontier-$name/policy.json" ] \
      || "$bin/export" --policy "$work/$name" --out "docs/results/policies/frontier-$name"
  done
  log "middle: done: $mout/report/report.md"
}
# --middle-only: step 4 alone, on runs already trained (it trains nothing).
if [ -n "$middle_only" ]; then
  for name in trainhb0.3 trainhb0.4 beta4-s1 beta4-s2; do
    [ -f "$work/$name/metrics.csv" ] && tail -n 1 "$work/$name/metrics.csv" | awk -F, '{ exit !($4 >= 32000) }' \
      || die "--middle-only: $work/$name is not a finished run (train it first: --only $name)"
  done
  middle
  exit 0
fi

# name, training seed, then the learner's --set override.
runs=(
  "beta2 0 env.fairness_exponent=2"
  "beta3 0 env.fairness_exponent=3"
  "beta4 0 env.fairness_exponent=4"
  "beta8 0 env.fairness_exponent=8"
  "trainhb0.1 0 mahppo.hold_back_margin=0.1"
  "trainhb0.5 0 mahppo.hold_back_margin=0.5"
  # The middle (issue 40): the training hold-back between 0.1 and 0.5, and two more seeds of
  # β = 4, the configuration best paid from fairness 0.84 to 0.97 on the 500 episodes.
  "trainhb0.3 0 mahppo.hold_back_margin=0.3"
  "trainhb0.4 0 mahppo.hold_back_margin=0.4"
  "beta4-s1 1 env.fairness_exponent=4"
  "beta4-s2 2 env.fairness_exponent=4"
)
finished() { # run dir → whether its metrics reached fast.toml's 32000 episodes
  [ -f "$1/metrics.csv" ] && tail -n 1 "$1/metrics.csv" | awk -F, '{ exit !($4 >= 32000) }'
}
for entry in "${runs[@]}"; do
  read -r name seed set <<<"$entry"
  dir="$work/$name"
  [ -z "$only" ] || [[ "$only" == *",$name,"* ]] || continue
  if finished "$dir"; then
    log "$name: already trained"
  elif ls "$dir"/checkpoints/update-* >/dev/null 2>&1; then
    log "$name: resuming"
    ./deploy/local.sh 2 --resume "$dir" >"$dir.out" 2>&1
  else
    log "$name: training (--seed $seed --set $set)"
    rm -rf "$dir"
    ./deploy/local.sh 2 --config deploy/fast.toml --seed "$seed" --set "$set" --out "$dir" >"$dir.out" 2>&1
  fi
done

[ -z "$train_only" ] || { log "trained (--train-only)"; exit 0; }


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
# The middle's runs are evaluated in step 4 only, on episodes no earlier point used.
middle_run() { case "$1" in trainhb0.3|trainhb0.4|beta4-s*) return 0 ;; esac; return 1; }
learned=("beta1 docs/results/policies/fast-s0")
for entry in "${runs[@]}"; do
  read -r name _ <<<"$entry"
  middle_run "$name" || learned+=("$name $work/$name")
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
middle
