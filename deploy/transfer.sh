#!/usr/bin/env bash
# ./deploy/transfer.sh [--work DIR] [--out DIR] [--episodes N] [--seed S] [--scales "m3 m10 ..."]
#
# Zero-shot transfer of a size-free policy (issue 41, part 6), unattended and resumable:
#   1. trains deploy/entity.toml at the paper's scenario (M3 K9 N3), training seed 0, into
#      WORK/entity-m3-s0 (~6 min on a 2-core machine; a finished run is skipped, an
#      interrupted one resumed);
#   2. exports it to docs/results/policies/entity-m3;
#   3. evaluates it without retraining at every scale of deploy/scale/ (default m3 m10 m30
#      m64), and heuristic-loiter and heuristic-fair:0.7 there, on N episodes (default 500) of
#      evaluation seed S (default 4242, used by no other published evaluation): the same
#      episodes for the three;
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
    -h|--help) sed -n 2,18p "$0"; exit 0 ;;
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

run="$work/entity-m3-s0"
if [ -f "$run/metrics.csv" ] && tail -n 1 "$run/metrics.csv" | awk -F, '{ exit !($4 >= 32000) }'; then
  log "entity-m3-s0: already trained"
elif ls "$run"/checkpoints/update-* >/dev/null 2>&1; then
  log "entity-m3-s0: resuming"
  ./deploy/local.sh 2 --resume "$run" >"$run.out" 2>&1
else
  log "entity-m3-s0: training deploy/entity.toml at m3"
  ./deploy/local.sh 2 --config deploy/entity.toml --seed 0 --out "$run" >"$run.out" 2>&1
fi
policy=docs/results/policies/entity-m3
[ -f "$policy/policy.json" ] || "$bin/export" --policy "$run" --out "$policy"

for s in $scales; do
  for entry in "entity $policy" "heuristic-loiter heuristic-loiter" "heuristic-fair-0.7 heuristic-fair:0.7"; do
    read -r name p <<<"$entry"
    dir="$work/evals/$name-$s-$seed-$episodes"
    [ -f "$dir/summary.json" ] && continue
    log "evaluating $name at $s ($episodes episodes of seed $seed)"
    t0=$(date +%s)
    "$bin/eval" --policy "$p" --config deploy/entity.toml --config "deploy/scale/$s.toml" \
      --episodes "$episodes" --seed "$seed" --out "$dir" 2>>"$work/eval.log"
    log "$name at $s: $(( $(date +%s) - t0 )) s"
  done
done

mkdir -p "$out/runs/entity-m3-s0" "$out/evals"
cp "$run/metrics.csv" "$run/config.toml" "$out/runs/entity-m3-s0/"
{
  echo "# Zero-shot transfer: an entity policy trained at m3 only"
  echo
  echo "Made by \`./deploy/transfer.sh --episodes $episodes --seed $seed\` (issue 41): the policy"
  echo "\`docs/results/policies/entity-m3\` (deploy/entity.toml at the paper's scenario, training"
  echo "seed 0) evaluated without retraining at each scale of \`deploy/scale/\`, beside the two"
  echo "heuristics on the same episodes. Means with 95% intervals over the episodes."
  for s in $scales; do
    rows=()
    for name in entity heuristic-loiter heuristic-fair-0.7; do
      src="$work/evals/$name-$s-$seed-$episodes"
      dst="$out/evals/$name-$s-$seed-$episodes"
      mkdir -p "$dst"
      cp "$src/summary.json" "$src/episodes.csv" "$dst/"
      rows+=(--row "$name=$dst")
    done
    echo
    echo "## $s"
    echo
    "$bin/study-table" "${rows[@]}" --columns return,final_fairness,energy_kj
  done
} >"$out/transfer.md"
log "done: $out/transfer.md"
