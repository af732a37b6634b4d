#!/usr/bin/env bash
# ./deploy/reproduce.sh [--seeds N] [--episodes E] [--eval-episodes K] [--actors A] [--work DIR] [--out DIR]
#                       [--config FILE]
#
# Reproduces the paper's Section IV on this machine, unattended:
#   1. trains MAHPPO-AM and HPPO with the paper's settings (deploy/default.toml), N seeds each
#      (default 3), with ./deploy/local.sh A (default 2 actors);
#   2. evaluates every trained run (the mode of each distribution, and sampling), plus
#      Exploration, random and the heuristic, over K episodes (default 100) on seeds disjoint
#      from training;
#   3. runs the energy-efficiency sweep T ∈ {40, 50, 60, 70, 80} for MAHPPO-AM;
#   4. writes the report (figures + report.md) into DIR (default docs/results), with
#      DIR/findings.md (if present) as its "Findings" section, and copies the small result
#      files there (summary.json and episodes.csv of each evaluation, metrics.csv of each run).
# Training runs live in --work (default runs/reproduce). Re-running continues: finished runs are
# skipped, interrupted ones resumed from their newest checkpoint. --config FILE (default
# deploy/default.toml) is the scenario of training and of every evaluation, e.g.
#   ./deploy/reproduce.sh --config deploy/tangential.toml --work runs/reproduce-tangential \
#     --out docs/results/tangential
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "reproduce.sh: error: $*" >&2; exit 2; }
seeds=3 episodes=2000 eval_episodes=100 actors=2 work=runs/reproduce out=docs/results
config=deploy/default.toml
while [ $# -gt 0 ]; do
  case "$1" in
    --seeds) seeds="${2:?}"; shift 2 ;;
    --episodes) episodes="${2:?}"; shift 2 ;;
    --eval-episodes) eval_episodes="${2:?}"; shift 2 ;;
    --actors) actors="${2:?}"; shift 2 ;;
    --work) work="${2:?}"; shift 2 ;;
    --out) out="${2:?}"; shift 2 ;;
    --config) config="${2:?}"; shift 2 ;;
    -h|--help) sed -n 2,20p "$0"; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done
for v in "$seeds" "$episodes" "$eval_episodes" "$actors"; do
  [[ "$v" =~ ^[0-9]+$ ]] && [ "$v" -ge 1 ] || die "counts must be numbers ≥ 1, got '$v'"
done
[ -f "$config" ] || die "--config $config: no such file"

start=$(date +%s)
log() { echo "reproduce.sh [$(( $(date +%s) - start )) s]: $*" >&2; }
./deploy/setup-libtorch.sh
cargo build --release --locked -p learner -p actor -p experiments
bin=target/release
mkdir -p "$work" "$out"

# Episodes finished by a run (0 if none).
finished_episodes() {
  [ -f "$1/metrics.csv" ] || { echo 0; return; }
  tail -n 1 "$1/metrics.csv" | awk -F, 'NR == 1 && $4 ~ /^[0-9]+$/ { print $4; exit } { print 0 }'
}

runs=()
for algo in mahppo hppo; do
  for ((s = 0; s < seeds; s++)); do
    dir="$work/$algo-seed$s"
    runs+=("$dir")
    done_eps=$(finished_episodes "$dir")
    if [ "$done_eps" -ge "$episodes" ]; then
      log "$algo seed $s: already trained ($done_eps episodes)"
    elif ls "$dir"/checkpoints/update-* >/dev/null 2>&1; then
      log "$algo seed $s: resuming ($done_eps episodes so far)"
      ./deploy/local.sh "$actors" --resume "$dir" --episodes "$episodes" >"$dir.out" 2>&1
    else
      log "$algo seed $s: training"
      rm -rf "$dir"
      ./deploy/local.sh "$actors" --config "$config" --algo "$algo" --seed "$s" \
        --episodes "$episodes" --out "$dir" >"$dir.out" 2>&1
    fi
  done
done

evals=()
evaluate() { # name, eval args...
  local name="$1"; shift
  "$bin/eval" --episodes "$eval_episodes" --seed 0 --out "$work/eval/$name" "$@" 2>>"$work/eval.log"
  evals+=("$work/eval/$name")
}
log "evaluating"
for dir in "${runs[@]}"; do
  evaluate "$(basename "$dir")" --policy "$dir"
  # The policy as trained (sampling), beside its mode.
  evaluate "$(basename "$dir")-sampled" --policy "$dir" --stochastic
done
evaluate exploration --policy exploration --config "$config"
evaluate random --policy random --config "$config"
evaluate heuristic --policy heuristic --config "$config"
for t in 40 50 70 80; do
  for ((s = 0; s < seeds; s++)); do
    evaluate "mahppo-seed$s-T$t" --policy "$work/mahppo-seed$s" --slots "$t"
  done
done

log "writing the report"
notes=()
[ -f "$out/findings.md" ] && notes=(--notes "$out/findings.md")
"$bin/report" --runs "${runs[@]}" --evals "${evals[@]}" --out "$out" "${notes[@]}"
for e in "${evals[@]}"; do
  mkdir -p "$out/evals/$(basename "$e")"
  cp "$e/summary.json" "$e/episodes.csv" "$out/evals/$(basename "$e")/"
done
for r in "${runs[@]}"; do
  mkdir -p "$out/runs/$(basename "$r")"
  cp "$r/metrics.csv" "$r/config.toml" "$out/runs/$(basename "$r")/"
done
log "done: $out/report.md (wall time $(( $(date +%s) - start )) s)"
