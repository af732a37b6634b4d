#!/usr/bin/env bash
# ./deploy/study.sh [--stages LIST] [--seeds N] [--first-seed S] [--eval-episodes K] [--actors A] [--work DIR] [--out DIR]
#
# Issue 12's learning study, unattended and resumable: re-run the same command and finished
# runs and evaluations are skipped, an interrupted run resumes from its newest checkpoint.
# Stages, run in the order given (default: references,paper,ablation,tuned,hppo,readings):
#   references  heuristic, heuristic-loiter, random, Exploration (no training);
#   paper       the paper's configuration (deploy/default.toml), N seeds (default 3) to 20k
#               episodes, evaluated at 2k, 6k, 10k and 20k episodes;
#   ablation    each option beyond the paper alone, seed 0, 10k episodes; compared with the
#               paper run's 10k checkpoint (same seed, same schedule up to there);
#   tuned       deploy/tuned.toml (the combination the ablation supports), N seeds to 20k,
#               evaluated at the same milestones;
#   hppo        HPPO under the paper's and the tuned configuration, seed 0, 20k episodes;
#   pointer     deploy/pointer.toml: the tuned configuration with the pointer-style
#               assignment head (mahppo.assignment_head = "pointer"), N seeds to 20k, the
#               same milestones
#               (not in the default list: run it with --stages pointer);
#   attention   deploy/attention.toml: pointer.toml with an attention summary of the GUs for
#               every branch (mahppo.branch_input = "gu_attention"), N seeds to 20k, the same
#               milestones (not in the default list either);
#   imitation   deploy/imitation.toml: attention.toml started from a behaviour clone of
#               heuristic-loiter (mahppo.imitation), seed 0 to 10k episodes, evaluated at 2k,
#               6k and 10k, and the clone alone before any PPO update (not in the default list);
#   toward      deploy/toward.toml: attention.toml with each heading a turn from the served GUs'
#               bearing (mahppo.azimuth = "toward_served"), N seeds to 20k, the same milestones
#               (not in the default list);
#   holdback    deploy/toward.toml trained with the fairness hold-back (mahppo.hold_back_margin
#               = 1.0: GUs served more than 2× the mean share wait), N seeds to 20k, the same
#               milestones, beside heuristic-fair at margins 0.7 and 0.1 (not in the default list);
#   readings    Exploration under the readings that could explain the paper's Exploration
#               (clipped-linear actions, the printed signed climb term, tangential energy);
#   efficiency  issue 33's levers, each alone against deploy/fast.toml (seed 0): the paper's
#               network widths, its K̄ = 20 and B = 256, its learning rate, a constant rate,
#               one learner thread, 8 envs per actor, M̄ = 4096. Each trains for a wall-clock budget
#               (SWARMRL_EFFICIENCY_BUDGET_S, default 600 s) and is evaluated on 500 episodes
#               of evaluation seed 7 beside heuristic-loiter and heuristic-fair:0.7; the table
#               (efficiency.md) gives updates and episodes in the budget, the training minutes
#               until the evaluation during training first clears heuristic-fair:0.7's upper
#               95% bound for good, and the final return (not in the default list;
#               SWARMRL_EFFICIENCY_VARIANTS=fast,paper-lr,... runs a subset).
# --first-seed S trains seeds S..N-1 only (the tables still pool every seed evaluated).
# Every evaluation: K episodes (default 100) on evaluation seeds no training sees, the mode of
# each distribution and sampling. Tables (mean ± 95% CI, seeds pooled) go to DIR (default
# docs/results/study): references.md, paper.md, ablation.md, tuned.md, hppo.md, readings.md,
# pointer.md, attention.md, imitation.md, toward.md, holdback.md, with each run's metrics.csv
# and config.toml under DIR/runs/ and each evaluation under DIR/evals/. A run whose milestone evaluations are all in DIR/evals is not trained again, so a
# fresh clone rebuilds the tables from the published evaluations and trains only what is missing.
# The study runs on the binaries of the checkout it is started from, copied to WORK/bin, so
# rebuilding the tree while it runs changes nothing. Cost on the 2-core Intel Xeon it was run on:
# about 8 min per 10k episodes (1.5–3× that on the AMD EPYC machines of now); the default plan is
# 3 × 20k + 6 × 10k + 3 × 20k + 2 × 20k ≈ 3 h 15 min of training there.
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "study.sh: error: $*" >&2; exit 2; }
stages=references,paper,ablation,tuned,hppo,readings
seeds=3 first_seed=0 eval_episodes=100 actors=2 work=runs/study out=docs/results/study
while [ $# -gt 0 ]; do
  case "$1" in
    --stages) stages="${2:?}"; shift 2 ;;
    --seeds) seeds="${2:?}"; shift 2 ;;
    --first-seed) first_seed="${2:?}"; shift 2 ;;
    --eval-episodes) eval_episodes="${2:?}"; shift 2 ;;
    --actors) actors="${2:?}"; shift 2 ;;
    --work) work="${2:?}"; shift 2 ;;
    --out) out="${2:?}"; shift 2 ;;
    -h|--help) sed -n 2,42p "$0"; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done
for v in "$seeds" "$eval_episodes" "$actors"; do
  [[ "$v" =~ ^[0-9]+$ ]] && [ "$v" -ge 1 ] || die "counts must be numbers ≥ 1, got '$v'"
done
[[ "$first_seed" =~ ^[0-9]+$ ]] && [ "$first_seed" -lt "$seeds" ] ||
  die "--first-seed must be a number below --seeds ($seeds), got '$first_seed'"
IFS=, read -r -a stage_list <<<"$stages"
for s in "${stage_list[@]}"; do
  case "$s" in references|paper|ablation|tuned|hppo|readings|pointer|attention|imitation|toward|holdback|efficiency) ;;
    *) die "unknown stage '$s' (references, paper, ablation, tuned, hppo, readings, pointer, attention, imitation, toward, holdback, efficiency)" ;; esac
done

start=$(date +%s)
log() { echo "study.sh [$(( $(date +%s) - start )) s]: $*" >&2; }
./deploy/setup-libtorch.sh
cargo build --release --locked -p learner -p actor -p experiments
bin="$work/bin"
mkdir -p "$bin" "$work/configs" "$work/eval" "$out/runs" "$out/evals"
for b in learner actor eval study-table; do
  cp "target/release/$b" "$bin/$b.new" && mv "$bin/$b.new" "$bin/$b"
done
# Evaluations published by an earlier study (say on another machine) are taken, not run again.
for published_eval in "$out"/evals/*/; do
  published_eval="${published_eval%/}"
  taken="$work/eval/$(basename "$published_eval")"
  if [ -f "$published_eval/episodes.csv" ] && [ ! -f "$taken/episodes.csv" ]; then
    rm -rf "$taken" && cp -r "$published_eval" "$taken"
  fi
done

# A study configuration: the paper's, every checkpoint kept (the milestones are evaluated from
# them), plus the TOML lines given for [env] and [mahppo] ("" for none).
write_config() { # name, env lines, mahppo lines
  printf '# %s (written by deploy/study.sh; every field not here is the paper'"'"'s)\n[env]\n%b\n[mahppo]\n%b\n[run]\nkeep_checkpoints = 100000\n' \
    "$1" "$2" "$3" >"$work/configs/$1.toml"
}
# deploy/$1.toml as study configuration $2 (default $1): every checkpoint kept (the
# milestones are evaluated from them), the line $3 (if given) added to [mahppo], the rest of
# its [run] section as it is.
write_deploy_config() {
  [ -f "deploy/$1.toml" ] || die "deploy/$1.toml is missing"
  awk -v extra="${3:-}" 'BEGIN { done = 0 } /^keep_checkpoints/ { next }
       { print } /^\[mahppo\]/ && extra != "" { print extra }
       /^\[run\]/ { print "keep_checkpoints = 100000"; done = 1 }
       END { if (!done) { print "[run]"; print "keep_checkpoints = 100000" } }' \
    "deploy/$1.toml" >"$work/configs/${2:-$1}.toml"
}
# The tuned configuration: deploy/tuned.toml.
write_tuned() {
  [ -f deploy/tuned.toml ] || die "deploy/tuned.toml is missing: choose it from $out/ablation.md"
  write_deploy_config tuned
}

finished_episodes() {
  [ -f "$1/metrics.csv" ] || { echo 0; return; }
  tail -n 1 "$1/metrics.csv" | awk -F, 'NR == 1 && $4 ~ /^[0-9]+$/ { print $4; exit } { print 0 }'
}

# Trains (or resumes) run directory $1 from config $2 with seed $3 and algorithm $4 to $5 episodes.
train() {
  local dir="$1" config="$2" seed="$3" algo="$4" episodes="$5" done_eps
  done_eps=$(finished_episodes "$dir")
  if [ "$done_eps" -ge "$episodes" ]; then
    log "$(basename "$dir"): trained ($done_eps episodes)"
  elif ls "$dir"/checkpoints/update-* >/dev/null 2>&1; then
    log "$(basename "$dir"): resuming at $done_eps of $episodes episodes"
    "$bin/learner" --spawn-actors "$actors" --service "swarmrl-study-$$" --resume "$dir" \
      --episodes "$episodes" >>"$dir.out" 2>&1
  else
    log "$(basename "$dir"): training to $episodes episodes"
    rm -rf "$dir"
    "$bin/learner" --spawn-actors "$actors" --service "swarmrl-study-$$" --config "$config" \
      --algo "$algo" --seed "$seed" --episodes "$episodes" --out "$dir" >"$dir.out" 2>&1
  fi
  # A learner stopped by a signal exits 0 after its checkpoint: only the counter says whether
  # the run is complete (before, an interrupted run was evaluated as if it were).
  done_eps=$(finished_episodes "$dir")
  if [ "$done_eps" -lt "$episodes" ]; then
    log "$(basename "$dir"): stopped at $done_eps of $episodes episodes; run study.sh again to resume"
    exit 1
  fi
  mkdir -p "$out/runs/$(basename "$dir")"
  cp "$dir/metrics.csv" "$dir/config.toml" "$out/runs/$(basename "$dir")/"
}

# The first checkpoint of run $1 with at least $2 episodes (an error if none has).
checkpoint_at() {
  local c eps last=""
  for c in "$1"/checkpoints/update-*; do
    # The learner's counter in "extra" (the [mahppo] section has an "episodes" too: E_p).
    eps=$(sed -n '/"extra"/,$ s/.*"episodes": *\([0-9]*\).*/\1/p' "$c/checkpoint.json" | head -n 1)
    last="$c"
    [ "${eps:-0}" -ge "$2" ] && { echo "$c"; return; }
  done
  log "$(basename "$1"): no checkpoint has $2 episodes (the last is $last)"
  return 1
}

# Evaluates (mode and sampled) into $work/eval/$1[-sampled] with the eval arguments after it,
# and publishes each evaluation to $out/evals.
evaluate() {
  local name="$1" n; shift
  local e="$work/eval/$name"
  [ -f "$e/episodes.csv" ] || "$bin/eval" --episodes "$eval_episodes" --seed 0 --out "$e" "$@" \
    2>>"$work/eval.log"
  e="$work/eval/$name-sampled"
  [ -f "$e/episodes.csv" ] || "$bin/eval" --episodes "$eval_episodes" --seed 0 --out "$e" \
    --stochastic "$@" 2>>"$work/eval.log"
  # Published without trajectories.csv (3 MB each; the tables need episodes and summary only).
  for n in "$name" "$name-sampled"; do
    [ -f "$out/evals/$n/episodes.csv" ] || {
      rm -rf "$out/evals/$n" && mkdir -p "$out/evals/$n" &&
        cp "$work/eval/$n/episodes.csv" "$work/eval/$n/summary.json" "$out/evals/$n/"
    }
  done
}

# True when every milestone evaluation of run $1 (mode and sampled) is published in $out/evals
# with the eval episode count asked for: the run need not be trained again to make the tables.
published() {
  local name="$1" m n; shift
  for m in "$@"; do
    for n in "$name-$((m / 1000))k" "$name-$((m / 1000))k-sampled"; do
      [ -f "$out/evals/$n/episodes.csv" ] || return 1
      [ "$(($(wc -l <"$out/evals/$n/episodes.csv") - 1))" -eq "$eval_episodes" ] || return 1
    done
  done
}

# Evaluates run $1 at every milestone episode count given after it, as $work/eval/<run>-<k>k.
evaluate_milestones() {
  local dir="$1" m checkpoint; shift
  if published "$(basename "$dir")" "$@"; then
    for m in "$@"; do evaluate "$(basename "$dir")-$((m / 1000))k"; done
    return
  fi
  for m in "$@"; do
    checkpoint=$(checkpoint_at "$dir" "$m")  # an assignment, so set -e stops at a missing one
    evaluate "$(basename "$dir")-$((m / 1000))k" --policy "$checkpoint"
  done
}

# "label=eval dirs of every seed joined by +", for run prefix $1, suffix $2, label $3.
row_over_seeds() {
  local dirs=() s
  for ((s = 0; s < seeds; s++)); do
    [ -f "$work/eval/$1-seed$s-$2/episodes.csv" ] && dirs+=("$work/eval/$1-seed$s-$2")
  done
  [ ${#dirs[@]} -gt 0 ] || return 0
  local IFS=+
  local what="${#dirs[@]} seeds"; [ ${#dirs[@]} -eq 1 ] && what="1 seed"
  echo "$3 ($what)=${dirs[*]}"
}

table() { # out file, rows...
  local file="$1" args=(); shift
  local r
  for r in "$@"; do [ -n "$r" ] && args+=(--row "$r"); done
  [ ${#args[@]} -gt 0 ] && "$bin/study-table" "${args[@]}" --out "$out/$file"
  log "wrote $out/$file"
}

references_rows() {
  local p
  for p in heuristic heuristic-loiter random exploration; do
    echo "$p=$work/eval/$p"
    echo "$p (sampled)=$work/eval/$p-sampled"
  done
}

milestones=(2000 6000 10000 20000)
stage_references() {
  local p
  for p in heuristic heuristic-loiter random exploration; do
    evaluate "$p" --policy "$p"
  done
  mapfile -t rows < <(references_rows)
  table references.md "${rows[@]}"
}

# Trains and evaluates $1 (paper|tuned) with algorithm $2 for the seeds given after them.
train_config() {
  local name="$1" algo="$2" s; shift 2
  for s in "$@"; do
    if published "$name-seed$s" "${milestones[@]}"; then
      log "$name-seed$s: evaluations published in $out/evals, not trained again"
    else
      train "$work/$name-seed$s" "$work/configs/$name.toml" "$s" "$algo" 20000
    fi
    evaluate_milestones "$work/$name-seed$s" "${milestones[@]}"
  done
}

milestone_rows() { # run prefix, label
  local m
  for m in "${milestones[@]}"; do
    row_over_seeds "$1" "$((m / 1000))k" "$2, $((m / 1000))k episodes"
    row_over_seeds "$1" "$((m / 1000))k-sampled" "$2, $((m / 1000))k episodes, sampled"
  done
}

stage_paper() {
  write_config paper "" ""
  train_config paper mahppo $(seq "$first_seed" $((seeds - 1)))
  mapfile -t rows < <(milestone_rows paper "paper"; references_rows)
  table paper.md "${rows[@]}"
}

# Each option alone: name, [env] lines, [mahppo] lines. (`azimuth = "circular"` and
# `power_shares = "subcarriers"` were retired after commit 1b711e5, issue 30; their published
# rows stay in docs/results/study/ablation.md and docs/results/README.md.)
ablations=(
  "extras|observation_extras = true|"
  "gamma099||gamma = 0.99"
  "orthogonal||init = \"orthogonal\""
  "linear-lr||lr_schedule = \"linear\""
)
stage_ablation() {
  local a name env mahppo rows=()
  # The paper run at 10k is the baseline (same seed; a constant rate, so the same schedule).
  write_config paper "" ""
  published paper-seed0 10000 || train "$work/paper-seed0" "$work/configs/paper.toml" 0 mahppo 20000
  evaluate_milestones "$work/paper-seed0" 10000
  rows+=("paper (seed 0)=$work/eval/paper-seed0-10k" "paper (seed 0), sampled=$work/eval/paper-seed0-10k-sampled")
  for a in "${ablations[@]}"; do
    IFS='|' read -r name env mahppo <<<"$a"
    write_config "$name" "$env" "$mahppo"
    if published "ablation-$name" 10000; then
      evaluate "ablation-$name-10k"
    else
      train "$work/ablation-$name" "$work/configs/$name.toml" 0 mahppo 10000
      evaluate "ablation-$name-10k" --policy "$work/ablation-$name"
    fi
    rows+=("+ ${env}${mahppo}=$work/eval/ablation-$name-10k"
      "+ ${env}${mahppo}, sampled=$work/eval/ablation-$name-10k-sampled")
  done
  table ablation.md "${rows[@]}"
}

stage_tuned() {
  write_tuned
  train_config tuned mahppo $(seq "$first_seed" $((seeds - 1)))
  mapfile -t rows < <(milestone_rows tuned "tuned"; milestone_rows paper "paper"; references_rows)
  table tuned.md "${rows[@]}"
}

stage_pointer() {
  write_deploy_config pointer
  train_config pointer mahppo $(seq "$first_seed" $((seeds - 1)))
  mapfile -t rows < <(milestone_rows pointer "tuned + pointer head"; milestone_rows tuned "tuned";
    references_rows)
  table pointer.md "${rows[@]}"
}

stage_attention() {
  write_deploy_config attention
  train_config attention mahppo $(seq "$first_seed" $((seeds - 1)))
  mapfile -t rows < <(milestone_rows attention "pointer + GU attention";
    milestone_rows pointer "tuned + pointer head"; references_rows)
  table attention.md "${rows[@]}"
}

stage_imitation() {
  local clone="$work/imitation-clone-seed0" m rows=()
  write_deploy_config imitation
  # The clone alone: Exploration (no gradient step) for one buffer keeps the cloned weights.
  [ -f "$work/eval/imitation-clone-seed0/episodes.csv" ] ||
    train "$clone" "$work/configs/imitation.toml" 0 exploration 1
  evaluate imitation-clone-seed0 --policy "$clone"
  if published imitation-seed0 2000 6000 10000; then
    log "imitation-seed0: evaluations published in $out/evals, not trained again"
  else
    train "$work/imitation-seed0" "$work/configs/imitation.toml" 0 mahppo 10000
  fi
  evaluate_milestones "$work/imitation-seed0" 2000 6000 10000
  rows+=("clone of heuristic-loiter, before PPO (1 seed)=$work/eval/imitation-clone-seed0"
    "clone of heuristic-loiter, before PPO, sampled (1 seed)=$work/eval/imitation-clone-seed0-sampled")
  # Against attention.toml's seed 0, the same seed from scratch (if the attention stage ran).
  for m in 2 6 10; do
    rows+=("$(row_over_seeds imitation "${m}k" "clone + PPO, ${m}k episodes")"
      "$(row_over_seeds imitation "${m}k-sampled" "clone + PPO, ${m}k episodes, sampled")")
    if [ -f "$work/eval/attention-seed0-${m}k/episodes.csv" ]; then
      rows+=("pointer + GU attention, ${m}k episodes (1 seed)=$work/eval/attention-seed0-${m}k"
        "pointer + GU attention, ${m}k episodes, sampled (1 seed)=$work/eval/attention-seed0-${m}k-sampled")
    fi
  done
  mapfile -t -O "${#rows[@]}" rows < <(references_rows)
  table imitation.md "${rows[@]}"
}

# deploy/toward.toml; its runs are named attention-toward-seed<S> (findings §11).
stage_toward() {
  write_deploy_config toward attention-toward
  train_config attention-toward mahppo $(seq "$first_seed" $((seeds - 1)))
  mapfile -t rows < <(milestone_rows attention-toward "GU attention + toward_served";
    milestone_rows attention "pointer + GU attention"; references_rows)
  table toward.md "${rows[@]}"
}

# deploy/toward.toml trained with the hold-back at margin 1.0, the margin the hold-back at
# evaluation did best with on evaluation seed 1's episodes (findings §12; the tables use seed 0's).
stage_holdback() {
  local m
  write_deploy_config toward toward-holdback1 "hold_back_margin = 1.0"
  train_config toward-holdback1 mahppo $(seq "$first_seed" $((seeds - 1)))
  for m in 0.7 0.1; do evaluate "heuristic-fair-$m" --policy "heuristic-fair:$m"; done
  mapfile -t rows < <(milestone_rows toward-holdback1 "toward_served, trained with hold_back_margin = 1.0";
    milestone_rows attention-toward "GU attention + toward_served"
    for m in 0.7 0.1; do
      echo "heuristic-fair:$m=$work/eval/heuristic-fair-$m"
      echo "heuristic-fair:$m (sampled)=$work/eval/heuristic-fair-$m-sampled"
    done
    references_rows)
  table holdback.md "${rows[@]}"
}

stage_hppo() {
  local name
  write_config paper "" ""
  write_tuned
  for name in paper tuned; do
    if published "hppo-$name-seed0" 2000 20000; then
      log "hppo-$name-seed0: evaluations published in $out/evals, not trained again"
    else
      train "$work/hppo-$name-seed0" "$work/configs/$name.toml" 0 hppo 20000
    fi
    evaluate_milestones "$work/hppo-$name-seed0" 2000 20000
  done
  table hppo.md \
    "$(row_over_seeds paper 20k "MAHPPO-AM, paper, 20k")" \
    "$(row_over_seeds paper 20k-sampled "MAHPPO-AM, paper, 20k, sampled")" \
    "HPPO, paper, 20k (seed 0)=$work/eval/hppo-paper-seed0-20k" \
    "HPPO, paper, 20k (seed 0), sampled=$work/eval/hppo-paper-seed0-20k-sampled" \
    "$(row_over_seeds tuned 20k "MAHPPO-AM, tuned, 20k")" \
    "$(row_over_seeds tuned 20k-sampled "MAHPPO-AM, tuned, 20k, sampled")" \
    "HPPO, tuned, 20k (seed 0)=$work/eval/hppo-tuned-seed0-20k" \
    "HPPO, tuned, 20k (seed 0), sampled=$work/eval/hppo-tuned-seed0-20k-sampled"
}

# Readings of the paper's Exploration: name, [env] lines, [mahppo] lines.
readings=(
  "reading-paper||"
  "reading-clip||action_squash = \"clip\""
  "reading-signed-climb|descent_recovers_energy = true|"
  "reading-clip-signed-climb|descent_recovers_energy = true|action_squash = \"clip\""
  "reading-tangential|acceleration_energy = \"tangential\"|"
  "reading-tangential-clip|acceleration_energy = \"tangential\"|action_squash = \"clip\""
)
stage_readings() {
  local r name env mahppo rows=()
  for r in "${readings[@]}"; do
    IFS='|' read -r name env mahppo <<<"$r"
    write_config "$name" "$env" "$mahppo"
    evaluate "exploration-$name" --policy exploration --config "$work/configs/$name.toml"
    local what="${env}${mahppo:+${env:+, }$mahppo}"
    rows+=("Exploration, ${what:-our reading}=$work/eval/exploration-$name"
      "Exploration, ${what:-our reading}, sampled=$work/eval/exploration-$name-sampled")
  done
  local args=()
  for r in "${rows[@]}"; do args+=(--row "$r"); done
  "$bin/study-table" "${args[@]}" --versus-paper-exploration --out "$out/readings.md"
  log "wrote $out/readings.md"
}

# Issue 33's levers: name|--set overrides of deploy/fast.toml (space-separated).
efficiency_variants=(
  "fast|"
  "paper-widths|mahppo.actor_trunk=[256,128] mahppo.branch_width=64 mahppo.critic_hidden=[256,128,64]"
  "paper-reuse|mahppo.reuse=20 mahppo.minibatch_size=256"
  "paper-lr|mahppo.learning_rate=1e-4"
  "constant-lr|mahppo.lr_schedule=constant"
  "one-thread|run.learner_threads=1"
  "eight-envs|run.envs_per_actor=8"
  "double-buffer|mahppo.buffer_size=4096"
)
stage_efficiency() {
  local budget="${SWARMRL_EFFICIENCY_BUDGET_S:-600}" v name sets dir e args rows=() o
  local refs=(heuristic-loiter heuristic-fair:0.7)
  for e in "${refs[@]}"; do
    [ -f "$work/eval/efficiency-$e/episodes.csv" ] || "$bin/eval" --policy "$e" --episodes 500 \
      --seed 7 --out "$work/eval/efficiency-$e" 2>>"$work/eval.log"
  done
  for v in "${efficiency_variants[@]}"; do
    IFS='|' read -r name sets <<<"$v"
    case ",${SWARMRL_EFFICIENCY_VARIANTS:-$name}," in *",$name,"*) ;; *) continue ;; esac
    dir="$work/efficiency-$name"
    if [ ! -f "$dir.done" ]; then
      log "efficiency-$name: training for $budget s"
      rm -rf "$dir"
      args=()
      for o in $sets; do args+=(--set "$o"); done
      # The budget is the run's: SIGINT ends it with a checkpoint of the last update.
      timeout -s INT "$budget" "$bin/learner" --spawn-actors "$actors" \
        --service "swarmrl-study-$$" --config deploy/fast.toml "${args[@]}" --seed 0 \
        --out "$dir" >"$dir.out" 2>&1 || true
      touch "$dir.done"
      mkdir -p "$out/runs/efficiency-$name"
      cp "$dir/metrics.csv" "$dir/config.toml" "$out/runs/efficiency-$name/"
    fi
    e="$work/eval/efficiency-$name"
    [ -f "$e/episodes.csv" ] || "$bin/eval" --policy "$dir" --episodes 500 --seed 7 --out "$e" \
      2>>"$work/eval.log"
    mkdir -p "$out/evals/efficiency-$name"
    cp "$e/episodes.csv" "$e/summary.json" "$out/evals/efficiency-$name/"
    [ ! -f "$e/final_rates.csv" ] || cp "$e/final_rates.csv" "$out/evals/efficiency-$name/"
    rows+=("$name|$sets|$dir/metrics.csv|$e")
  done
  python3 - "$work/eval/efficiency-heuristic-fair:0.7" "${rows[@]}" >"$out/efficiency.md" <<'PY'
import csv, json, sys
def stat(d):
    m = json.load(open(d + "/summary.json"))["metrics"]["return"]
    return m["mean"], m["ci95"]
fair_mean, fair_ci = stat(sys.argv[1])
bar = fair_mean + fair_ci
print(f"Each lever alone against deploy/fast.toml, seed 0, a wall-clock budget per run; final "
      f"return on 500 episodes of evaluation seed 7 (mode). Time to heuristic: training minutes "
      f"until the 64-episode evaluation during training clears heuristic-fair:0.7's upper 95% "
      f"bound ({bar:.2f}) and stays above it.\n")
print("| variant | overrides | updates | episodes | training min | time to heuristic (min) | final return |")
print("|---|---|---|---|---|---|---|")
for row in sys.argv[2:]:
    name, sets, metrics, ev = row.split("|")
    rows = list(csv.DictReader(open(metrics)))
    evals = [(float(r["train_s"]) / 60, float(r["eval_return"])) for r in rows
             if r.get("eval_return", "NaN") != "NaN"]
    t = next((m for i, (m, _) in enumerate(evals) if all(v > bar for _, v in evals[i:])), None)
    mean, ci = stat(ev)
    last = rows[-1] if rows else {}
    print(f"| {name} | `{sets or 'deploy/fast.toml'}` | {last.get('update', 0)} | {last.get('episodes', 0)} | "
          f"{float(last.get('train_s', 'nan')) / 60:.1f} | {'—' if t is None else f'{t:.1f}'} | {mean:.2f} ± {ci:.2f} |")
PY
  log "wrote $out/efficiency.md"
}

for s in "${stage_list[@]}"; do
  log "stage $s"
  "stage_$s"
done
log "done (wall time $(( $(date +%s) - start )) s): tables in $out"
