#!/usr/bin/env bash
# ./deploy/finetune.sh [--work DIR] [--out DIR] [--m10-episodes N] [--episodes N] [--seed S]
#
# Fine-tuning the m3 policy at m10 against training at m10 from scratch (issue 41, part 6),
# unattended and resumable:
#   1. trains deploy/entity.toml at m3 (the paper's scenario), training seed 0, 32,000
#      episodes, into WORK/entity-m3-s0: transfer.sh's m3 run, made again;
#   2. copies it to WORK/entity-m3-ft-m10 and resumes the copy at deploy/scale/m10.toml for N
#      more episodes (default 9,600): a size-free policy resumes at another swarm size;
#      fast.toml's learning-rate schedule runs on over the new total (32,000 + N);
#   3. trains at m10 from scratch, training seed 0, 19,200 episodes (transfer.sh's
#      entity-m10-s0, whose learning columns it must repeat), into WORK/entity-m10-s0;
#   both m10 runs evaluate the policy during training every 5 updates (64 held-out
#      episodes), which changes none of their learning columns;
#   4. exports the fine-tuned policy to docs/results/policies/entity-m3-ft-m10 and evaluates
#      it at m10 on the 500 episodes of seed 4242 of transfer.md (the heuristics' and the
#      other two policies' evaluations there are transfer.sh's, in DIR/evals);
#   5. copies the runs' metrics and the evaluation into DIR (default docs/results/scale) and
#      writes DIR/finetune.md (deploy/finetune_table.py: the time each run took to clear
#      both heuristics, and the returns).
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "finetune.sh: error: $*" >&2; exit 2; }
work=runs/finetune out=docs/results/scale more=9600 episodes=500 seed=4242
while [ $# -gt 0 ]; do
  case "$1" in
    --work) work="${2:?}"; shift 2 ;;
    --out) out="${2:?}"; shift 2 ;;
    --m10-episodes) more="${2:?}"; shift 2 ;;
    --episodes) episodes="${2:?}"; shift 2 ;;
    --seed) seed="${2:?}"; shift 2 ;;
    -h|--help) sed -n 2,21p "$0"; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done
[[ "$more" =~ ^[0-9]+$ ]] && [ "$more" -ge 1 ] || die "--m10-episodes must be a number ≥ 1"
[[ "$episodes" =~ ^[0-9]+$ ]] && [ "$episodes" -ge 1 ] || die "--episodes must be a number ≥ 1"
[[ "$seed" =~ ^[0-9]+$ ]] || die "--seed must be a number"
for e in heuristic-loiter heuristic-fair-0.7 entity entity-m10; do
  [ -f "$out/evals/$e-m10-$seed-$episodes/summary.json" ] \
    || die "no $out/evals/$e-m10-$seed-$episodes: run ./deploy/transfer.sh --episodes $episodes --seed $seed first"
done

start=$(date +%s)
log() { echo "finetune.sh [$(( $(date +%s) - start )) s]: $*" >&2; }
./deploy/setup-libtorch.sh
cargo build --release --locked -p learner -p actor -p experiments
bin=target/release
mkdir -p "$work/evals" "$out"
m3_total=32000
eval_every=(--set run.eval_every_updates=5)

log "m3: entity-m3-s0"
./deploy/train-or-resume.sh "$work/entity-m3-s0" "$m3_total" --config deploy/entity.toml \
  --config deploy/scale/m3.toml --seed 0

ft="$work/entity-m3-ft-m10" ft_total=$((m3_total + more))
if [ ! -d "$ft" ]; then
  # The copy's checkpoints are the m3 run's; the resume below appends the m10 updates to its
  # metrics.csv, after the m3 rows.
  cp -r "$work/entity-m3-s0" "$ft.tmp" && mv "$ft.tmp" "$ft"
fi
log "fine-tune: $ft to $ft_total episodes at m10"
./deploy/train-or-resume.sh "$ft" "$ft_total" --config deploy/entity.toml \
  --config deploy/scale/m10.toml --seed 0 "${eval_every[@]}"

log "from scratch: entity-m10-s0"
./deploy/train-or-resume.sh "$work/entity-m10-s0" 19200 --config deploy/entity.toml \
  --config deploy/scale/m10.toml --seed 0 "${eval_every[@]}"

policy=docs/results/policies/entity-m3-ft-m10
[ -f "$policy/policy.json" ] || "$bin/export" --policy "$ft" --out "$policy"
name=entity-m3-ft-m10-m10-$seed-$episodes
if [ ! -f "$work/evals/$name/summary.json" ]; then
  log "evaluating the fine-tuned policy at m10 ($episodes episodes of seed $seed)"
  "$bin/eval" --policy "$policy" --config deploy/entity.toml --config deploy/scale/m10.toml \
    --episodes "$episodes" --seed "$seed" --out "$work/evals/$name" 2>>"$work/eval.log"
fi
mkdir -p "$out/evals/$name"
cp "$work/evals/$name/summary.json" "$work/evals/$name/episodes.csv" "$out/evals/$name/"
# The rerun from scratch is transfer.sh's entity-m10-s0 evaluated more often: a name of its own.
for r in "entity-m3-ft-m10 entity-m3-ft-m10" "entity-m10-s0 entity-m10-s0-eval5"; do
  read -r from to <<<"$r"
  mkdir -p "$out/runs/$to"
  cp "$work/$from/metrics.csv" "$work/$from/config.toml" "$out/runs/$to/"
done
# Same configuration and seed, so the same weights as transfer.sh's run (exported there).
[ -d "$work/entity-m10-s0-policy" ] || "$bin/export" --policy "$work/entity-m10-s0" \
  --out "$work/entity-m10-s0-policy"
python3 deploy/finetune_table.py --out "$out" --seed "$seed" --episodes "$episodes" \
  --m3-episodes "$m3_total" --m10-episodes "$more" \
  --rerun-policy "$work/entity-m10-s0-policy" --published-policy docs/results/policies/entity-m10 \
  >"$out/finetune.md"
log "done: $out/finetune.md"
