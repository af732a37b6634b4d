#!/usr/bin/env bash
# ./deploy/train-or-resume.sh RUN EPISODES [local.sh ARGS...]
#
# Brings the run directory RUN to EPISODES episodes with `./deploy/local.sh 2`, its output in
# RUN.out: a finished run (the episodes of metrics.csv's last row ≥ EPISODES) is left alone, one
# with a checkpoint resumed with `--resume RUN ARGS --episodes EPISODES` (an interrupted run, or
# a copy of a size-free run to fine-tune at the scenario ARGS name), otherwise one is trained
# with `ARGS --episodes EPISODES --out RUN`. Says which on stderr. For the scripts that train
# unattended and resumably (transfer.sh, dense.sh, finetune.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: train-or-resume.sh RUN EPISODES [local.sh ARGS...]"
run="${1:?$usage}" total="${2:?$usage}"
shift 2
if [ -f "$run/metrics.csv" ] && tail -n 1 "$run/metrics.csv" | awk -F, -v t="$total" '{ exit !($4 >= t) }'; then
  echo "train-or-resume: $run: already trained" >&2
elif ls "$run"/checkpoints/update-* >/dev/null 2>&1; then
  echo "train-or-resume: $run: resuming with $* to $total episodes" >&2
  ./deploy/local.sh 2 --resume "$run" "$@" --episodes "$total" >>"$run.out" 2>&1
else
  echo "train-or-resume: $run: training $* to $total episodes" >&2
  ./deploy/local.sh 2 "$@" --episodes "$total" --out "$run" >"$run.out" 2>&1
fi
