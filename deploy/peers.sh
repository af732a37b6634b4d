#!/usr/bin/env bash
# ./deploy/peers.sh [--work DIR] [--out DIR] [--minutes M] [--episodes N] [--seed S]
#                   [--grid "ALGO:LR ..."] [--fast-episodes E]
#
# swarmrl beside TorchRL's multi-agent PPO (issue 42, part 4), on the paper's scenario, on
# this machine, one training at a time, unattended and resumable:
#   1. heuristic-loiter and heuristic-fair:0.7 evaluated on N episodes (default 500) of
#      evaluation seed S (default 2027, used by no other published evaluation);
#   2. swarmrl: deploy/fast.toml, training seed 0, E episodes (default 32,000, its own budget:
#      about 8 minutes here) into WORK/fast-s0, its evaluation during training as the run file
#      sets it; then evaluated on the same N episodes;
#   3. TorchRL: python/examples/torchrl_mappo.py for each ALGO:LR of the grid (default
#      "mappo:3e-4 mappo:1e-3 ippo:3e-4 ippo:1e-3", the example's other defaults), training seed
#      0, M minutes of training each (default 10), the policy's mode evaluated after every
#      iteration on 64 episodes of evaluation seed 1 (as fast.toml's evaluation during
#      training, on other held-out episodes), then on the same N episodes through
#      swarmrl.evaluate, into WORK/torchrl-ALGO-LR;
#   4. deploy/peers_table.py writes DIR (default docs/results)/peers.md, peers.json and
#      peers.svg (the evaluations during training against training time) from WORK.
# A finished step is skipped (a training is redone when it has no evaluation yet); WORK
# defaults to runs/peers.
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "peers.sh: error: $*" >&2; exit 2; }
work=runs/peers out=docs/results minutes=10 episodes=500 seed=2027
grid="mappo:3e-4 mappo:1e-3 ippo:3e-4 ippo:1e-3" fast_episodes=32000
while [ $# -gt 0 ]; do
  case "$1" in
    --work) work="${2:?}"; shift 2 ;;
    --out) out="${2:?}"; shift 2 ;;
    --minutes) minutes="${2:?}"; shift 2 ;;
    --episodes) episodes="${2:?}"; shift 2 ;;
    --seed) seed="${2:?}"; shift 2 ;;
    --grid) grid="${2:?}"; shift 2 ;;
    --fast-episodes) fast_episodes="${2:?}"; shift 2 ;;
    -h|--help) sed -n 2,21p "$0"; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done
[[ "$episodes" =~ ^[0-9]+$ ]] && [ "$episodes" -ge 1 ] || die "--episodes must be a number ≥ 1"
[[ "$seed" =~ ^[0-9]+$ ]] || die "--seed must be a number"
[[ "$fast_episodes" =~ ^[0-9]+$ ]] && [ "$fast_episodes" -ge 1 ] || die "--fast-episodes must be a number ≥ 1"
[[ "$minutes" =~ ^[0-9]+([.][0-9]+)?$ ]] && [ "$minutes" != 0 ] || die "--minutes must be a positive number"
for entry in $grid; do
  [[ "$entry" =~ ^(mappo|ippo):[0-9.eE+-]+$ ]] || die "--grid: '$entry' is not ALGO:LR (mappo or ippo)"
done

start=$(date +%s)
log() { echo "peers.sh [$(( $(date +%s) - start )) s]: $*" >&2; }
./deploy/setup-libtorch.sh
cargo build --release --locked -p learner -p actor -p experiments
bin=target/release
python_bin="$(./deploy/python-env.sh)"
mkdir -p "$work/evals"
# The CPU, as every timing here is named with (lscpu's model name, family and model; cores).
lscpu | awk -F: '/^Model name/ { gsub(/^ +/, "", $2); name = $2 }
  /^CPU family/ { gsub(/ /, "", $2); fam = $2 } /^Model:/ { gsub(/ /, "", $2); model = $2 }
  END { printf "%s, family %s model %s, ", name, fam, model }' >"$work/machine.txt"
echo "$(nproc) cores, $(awk '/MemTotal/ { printf "%.0f", $2 / 1048576 }' /proc/meminfo) GiB" >>"$work/machine.txt"

evaluate() { # name, policy
  local dir="$work/evals/$1-$seed-$episodes"
  [ -f "$dir/summary.json" ] && return 0
  log "evaluating $1 ($episodes episodes of seed $seed)"
  "$bin/eval" --policy "$2" --episodes "$episodes" --seed "$seed" --out "$dir" 2>>"$work/eval.log"
}
evaluate heuristic-loiter heuristic-loiter
evaluate heuristic-fair-0.7 heuristic-fair:0.7

log "swarmrl: deploy/fast.toml"
./deploy/train-or-resume.sh "$work/fast-s0" "$fast_episodes" --config deploy/fast.toml --seed 0
evaluate fast-s0 "$work/fast-s0"

for entry in $grid; do
  algo="${entry%%:*}" lr="${entry#*:}"
  dir="$work/torchrl-$algo-$lr"
  if [ -f "$dir/eval-$seed-$episodes.json" ]; then
    log "torchrl $algo lr $lr: done already"
    continue
  fi
  mkdir -p "$dir"
  log "torchrl $algo lr $lr: $minutes min of training"
  "$python_bin" python/examples/torchrl_mappo.py --algo "$algo" --lr "$lr" --seed 0 \
    --minutes "$minutes" --eval-every 1 --eval-during-episodes 64 --eval-during-seed 1 \
    --eval-episodes "$episodes" --eval-seed "$seed" --log "$dir/log.csv" \
    --eval-out "$dir/eval-$seed-$episodes.json" --save "$dir/policy.pt" >"$dir/out.txt" 2>&1 \
    || { tail -n 30 "$dir/out.txt" >&2; die "torchrl $algo lr $lr failed (log: $dir/out.txt)"; }
done

python3 deploy/peers_table.py --work "$work" --out "$out" --episodes "$episodes" --seed "$seed" \
  --minutes "$minutes" --grid "$grid"
log "done: $out/peers.md"
