#!/usr/bin/env bash
# Writes docs/results/README.md from docs/results/README.md.in: each line `<!-- table NAME -->`
# becomes the table NAME below, made by study-table from the committed evaluations (their
# episodes.csv and summary.json), so every number in a results table is regenerated, never
# typed, and each row's episodes and evaluation seed are its summary.json files'. The prose is
# README.md.in's; edit that, then run this. Every figure the prose of README.md, README.md.in,
# fast.md, frontier.md, findings.md and docs/build-times.md quotes is followed by a marker
# naming its source (deploy/quotes.py), rewritten from it here and checked with --check; and
# docs/results/peers.md, .json and .svg are made again from docs/results/peers/ (peers_table.py).
#   ./deploy/results.sh            rewrite docs/results/README.md and every quoted figure
#   ./deploy/results.sh --check    fail if README.md or a quoted figure is not what the data give
#   --bin DIR                      use DIR/study-table (e.g. target/debug) instead of building
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "results.sh: error: $*" >&2; exit 2; }
check="" bin=""
while [ $# -gt 0 ]; do
  case "$1" in
    --check) check=1 ;;
    --bin) [ $# -ge 2 ] || die "--bin needs a directory"; bin="$2"; shift ;;
    -h|--help) sed -n '2,9p' "$0"; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
  shift
done
if [ -z "$bin" ]; then
  ./deploy/setup-libtorch.sh >&2
  cargo build --release --locked -p experiments --bin study-table >&2
  bin=target/release
fi
[ -x "$bin/study-table" ] || die "$bin/study-table not found"

r=docs/results
s=$r/study/evals
cols=return,final_fairness,energy_kj
seeds() { # dir prefix, suffix, seeds...: dir-prefix-seedS-suffix joined by +
  local prefix="$1" suffix="$2"; shift 2
  local out="" s
  for s in "$@"; do out+="${out:++}${prefix}${s}${suffix}"; done
  echo "$out"
}

# One label, one run: a row label used twice (in any table of the page) must name evaluations
# of the same policies, or two different runs would read as one.
declare -A row_dirs=()
# Whether two +-joined lists of evaluations are of the same policies (summary.json's `policy`:
# the heuristic, or the trained run's checkpoint), so one label names one run; how many
# episodes of which seed each row is are the table's own columns.
same_policies() {
  python3 - "$1" "$2" <<'PY'
import json, sys
def key(d):
    s = json.load(open(f"{d}/summary.json"))
    return s["policy"]
a, b = (x.split("+") for x in sys.argv[1:3])
sys.exit(0 if len(a) == len(b) and all(key(x) == key(y) for x, y in zip(a, b)) else 1)
PY
}
st() {
  local prev="" arg label dirs
  for arg in "$@"; do
    if [ "$prev" = "--row" ]; then
      label="${arg%=*}" dirs="${arg##*=}"
      if [ -n "${row_dirs[$label]+x}" ] && [ "${row_dirs[$label]}" != "$dirs" ] \
         && ! same_policies "${row_dirs[$label]}" "$dirs"; then
        die "the row label '$label' names two different evaluations: ${row_dirs[$label]} and $dirs"
      fi
      row_dirs[$label]="$dirs"
    fi
    prev="$arg"
  done
  "$bin/study-table" "$@"
}

# Each table: its study-table arguments.
table() {
  case "$1" in
    paper) st --columns $cols \
      --row "MAHPPO-AM, the paper's configuration, 2k episodes: reproduce.sh's runs (3 seeds)=$(seeds $r/evals/mahppo-seed '' 0 1 2)" \
      --row "HPPO, the paper's configuration, 2k episodes: reproduce.sh's runs (3 seeds)=$(seeds $r/evals/hppo-seed '' 0 1 2)" \
      --row "Exploration (the mode of untrained MAHPPO-AM networks)=$r/evals/exploration" \
      --row "Random valid actions=$r/evals/random" \
      --row "Heuristic (k-means, hovering)=$r/evals/heuristic" ;;
    beat) st --columns $cols \
      --row "MAHPPO-AM, \`deploy/fast.toml\`, seed 0=$r/fast/evals/fast-s0-seed7-500" \
      --row "MAHPPO-AM, \`deploy/fast.toml\`, seed 1=$r/fast/evals/fast-s1-seed7-500" \
      --row "MAHPPO-AM, \`deploy/fast.toml\`, seed 2=$r/fast/evals/fast-s2-seed7-500" \
      --row "MAHPPO-AM, \`deploy/fast.toml\`, 3 seeds pooled=$(seeds $r/fast/evals/fast-s '-seed7-500' 0 1 2)" \
      --row "Heuristic-loiter (k-means, circling at 10 m/s)=$r/fast/evals/heuristic-loiter-seed7-500" \
      --row "Heuristic-fair:0.7 (loiter; a GU served > 1.7 × the mean share waits)=$r/fast/evals/heuristic-fair-0.7-seed7-500" ;;
    budget) st --columns $cols \
      --row "paper's configuration, 2k episodes: the study's runs (3 seeds)=$(seeds $s/paper-seed -2k 0 1 2)" \
      --row "paper's configuration, 20k episodes (3 seeds)=$(seeds $s/paper-seed -20k 0 1 2)" \
      --row "\`deploy/tuned.toml\`, 20k episodes (3 seeds)=$(seeds $s/tuned-seed -20k 0 1 2)" \
      --row "\`deploy/pointer.toml\`, 20k episodes (2 seeds)=$(seeds $s/pointer-seed -20k 0 1)" \
      --row "\`deploy/attention.toml\`, 20k episodes (3 seeds)=$(seeds $s/attention-seed -20k 0 1 2)" \
      --row "\`deploy/attention.toml\`, 40k episodes (2 seeds)=$(seeds $s/attention-seed -40k 0 1)" \
      --row "\`deploy/toward.toml\`, 40k episodes (2 seeds)=$(seeds $s/attention-toward-seed -40k 0 1)" \
      --row "\`deploy/imitation.toml\`, 10k episodes (seed 0)=$s/imitation-seed0-10k" \
      --row "Heuristic (k-means, hovering)=$s/heuristic" \
      --row "Heuristic-loiter=$s/heuristic-loiter" \
      --row "Heuristic-fair:0.7=$s/heuristic-fair-0.7" ;;
    options) st --columns $cols \
      --row "the paper's configuration=$s/paper-seed0-10k" \
      --row "+ \`env.observation_extras = true\`=$s/ablation-extras-10k" \
      --row "+ \`mahppo.gamma = 0.99\`=$s/ablation-gamma099-10k" \
      --row "+ \`mahppo.init = \"orthogonal\"\`=$s/ablation-orthogonal-10k" \
      --row "+ \`mahppo.lr_schedule = \"linear\"\`=$s/ablation-linear-lr-10k" \
      --row "+ \`mahppo.azimuth = \"circular\"\` (retired; results of 3ac0274)=$s/ablation-circular-10k" \
      --row "+ \`mahppo.power_shares = \"subcarriers\"\` (retired; results of 3ac0274)=$s/ablation-subcarriers-10k" \
      --row "\`deploy/tuned.toml\` (extras, orthogonal)=$s/tuned-seed0-10k" \
      --row "tuned + \`mahppo.idle = \"last_resort\"\` (retired; results of 47e896d)=$s/idle-last-resort-10k" \
      --row "tuned + \`mahppo.assignment_head = \"pointer\"\` (\`deploy/pointer.toml\`)=$s/pointer-seed0-10k" \
      --row "pointer + \`mahppo.idle = \"last_resort\"\` (retired; results of 4d081ea)=$s/pointer-lastresort-seed0-10k" \
      --row "pointer + \`mahppo.branch_input = \"gu_attention\"\` (\`deploy/attention.toml\`)=$s/attention-seed0-10k" \
      --row "attention + \`mahppo.azimuth = \"turn\"\` (retired; results of 4d081ea)=$s/attention-turn-seed0-10k" \
      --row "attention + \`mahppo.azimuth = \"toward_served\"\` (\`deploy/toward.toml\`)=$s/attention-toward-seed0-10k" \
      --row "attention + \`mahppo.imitation = \"heuristic_loiter\"\` (\`deploy/imitation.toml\`)=$s/imitation-seed0-10k" ;;
    efficiency) st --columns $cols \
      --row "\`deploy/fast.toml\`=$s/efficiency-fast" \
      --row "+ the paper's widths=$s/efficiency-paper-widths" \
      --row "+ the paper's reuse K̄ = 20, B = 256=$s/efficiency-paper-reuse" \
      --row "+ the paper's learning rate 1e-4=$s/efficiency-paper-lr" \
      --row "+ a constant learning rate=$s/efficiency-constant-lr" \
      --row "+ one learner thread=$s/efficiency-one-thread" \
      --row "+ eight envs per actor=$s/efficiency-eight-envs" \
      --row "+ M̄ = 4096=$s/efficiency-double-buffer" ;;
    fairness) st --columns return,final_fairness,fairness_carried \
      --row "MAHPPO-AM, the paper's configuration, 2k episodes: a main-job run (local.sh 2, seed 0)=$r/carried/evals/mahppo-100" \
      --row "HPPO, the paper's configuration, 2k episodes: a run of its own (seed 0)=$r/carried/evals/hppo-100" \
      --row "MAHPPO-AM trained with R̄_k never reset=$r/carried/evals/never-paper-100" \
      --row "HPPO trained with R̄_k never reset=$r/carried/evals/never-paper-hppo-100" \
      --row "Exploration=$r/carried/evals/exploration-100" \
      --row "Random valid actions=$r/carried/evals/random-100" \
      --row "Heuristic (hovering)=$r/carried/evals/heuristic-100" \
      --row "Heuristic-loiter=$r/carried/evals/heuristic-loiter-100" \
      --row "Heuristic-fair:0.7=$r/carried/evals/heuristic-fair-0.7-100" ;;
    fair-margins) local args=() m
      for m in 0 0.1 0.3 0.5 0.7 1 2; do
        args+=(--row "Heuristic-fair:$m=$s/heuristic-fair-$m-500")
      done
      args+=(--row "Heuristic-loiter=$s/heuristic-loiter-500")
      for m in 0.7 1 1.5; do
        args+=(--row "\`deploy/toward.toml\` 40k (seed 1), \`eval --hold-back $m\`=$s/attention-toward-seed1-40k-holdback$m-500")
      done
      args+=(--row "\`deploy/toward.toml\` 40k (seed 1)=$s/attention-toward-seed1-40k-500")
      st --columns $cols "${args[@]}" ;;
    energy) st --columns $cols --versus-paper-exploration \
      --row "Exploration, mode=$s/exploration" \
      --row "Exploration, sampled=$s/exploration-sampled" \
      --row "Exploration, sampled, clipped-linear actions=$s/exploration-reading-clip-sampled" \
      --row "Exploration, sampled, tangential acceleration=$s/exploration-reading-tangential-sampled" \
      --row "Exploration, sampled, tangential and clipped=$s/exploration-reading-tangential-clip-sampled" \
      --row "MAHPPO-AM 2k, reproduce.sh's runs (3 seeds), full acceleration (default)=$(seeds $r/evals/mahppo-seed '' 0 1 2)" \
      --row "MAHPPO-AM 2k, reproduce.sh's runs (3 seeds), tangential acceleration=$(seeds $r/tangential/evals/mahppo-seed '' 0 1 2)" \
      --row "Random valid actions, full=$r/evals/random" \
      --row "Random valid actions, tangential=$r/tangential/evals/random" ;;
    hppo) st --columns $cols \
      --row "MAHPPO-AM, the paper's configuration, 2k episodes: reproduce.sh's runs (3 seeds)=$(seeds $r/evals/mahppo-seed '' 0 1 2)" \
      --row "HPPO, the paper's configuration, 2k episodes: reproduce.sh's runs (3 seeds)=$(seeds $r/evals/hppo-seed '' 0 1 2)" \
      --row "MAHPPO-AM, paper's configuration, 20k (seed 0)=$s/paper-seed0-20k" \
      --row "HPPO, paper's configuration, 20k (seed 0)=$s/hppo-paper-seed0-20k" \
      --row "MAHPPO-AM, \`deploy/tuned.toml\`, 20k (seed 0)=$s/tuned-seed0-20k" \
      --row "HPPO, \`deploy/tuned.toml\`, 20k (seed 0)=$s/hppo-tuned-seed0-20k" \
      --row "MAHPPO-AM, tangential acceleration, 2k (3 seeds)=$(seeds $r/tangential/evals/mahppo-seed '' 0 1 2)" \
      --row "HPPO, tangential acceleration, 2k (3 seeds)=$(seeds $r/tangential/evals/hppo-seed '' 0 1 2)" ;;
    *) die "README.md.in names an unknown table '$1'" ;;
  esac
}

# Every figure the pages quote, against its source (deploy/quotes.py): the pages' prose, where
# each quoted figure carries a marker naming the committed file it comes from.
pages=(README.md docs/results/README.md.in docs/results/fast.md docs/results/frontier.md
       docs/results/findings.md docs/results/scale.md docs/build-times.md)
if [ -n "$check" ]; then
  python3 deploy/quotes.py --check "${pages[@]}" \
    || die "a quoted figure disagrees with its source (above); ./deploy/results.sh rewrites them"
else
  python3 deploy/quotes.py --write "${pages[@]}" || die "a quoted figure has no source (above)"
fi

# The peers page (deploy/peers.sh), made from its committed data in docs/results/peers/.
if [ -f "$r/peers/args.json" ]; then
  if [ -n "$check" ]; then
    python3 deploy/peers_table.py --out "$r" --check >&2 \
      || die "docs/results/peers.md is not what docs/results/peers/ gives (above)"
  else
    python3 deploy/peers_table.py --out "$r" || die "deploy/peers_table.py failed (above)"
  fi
fi

out="$(mktemp)"
trap 'rm -f "$out"' EXIT
{
  echo "<!-- Written by deploy/results.sh from README.md.in and the committed evaluations; edit those. -->"
  while IFS= read -r line || [ -n "$line" ]; do
    if [[ "$line" =~ ^\<\!--\ table\ ([a-z-]+)\ --\>$ ]]; then
      table "${BASH_REMATCH[1]}" || die "table ${BASH_REMATCH[1]} failed"
    else
      printf '%s\n' "$line"
    fi
  done <"$r/README.md.in"
} >"$out"

if [ -n "$check" ]; then
  if ! diff -u "$r/README.md" "$out" >&2; then
    die "docs/results/README.md is not what the evaluations give; run ./deploy/results.sh"
  fi
  echo "results.sh: docs/results/README.md is up to date" >&2
else
  cp "$out" "$r/README.md"
  echo "results.sh: wrote $r/README.md" >&2
fi
