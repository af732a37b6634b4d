#!/usr/bin/env bash
# ./deploy/chaos.sh [--minutes M] [--seed S] [--work DIR]
#
# A chaos soak (issue 32; not in CI): a deploy/fast.toml training run with a learner and two
# local actors over iceoryx2, sized to take about M minutes undisturbed (default 10), during
# which a schedule drawn from S (default 1) injects, every 15–30 s:
#   kill-actor    SIGKILL an actor, restart it 1 s later;
#   stop-actor    SIGSTOP an actor for longer than the heartbeat timeout, then SIGCONT;
#   stop-all      SIGSTOP the learner and both actors for longer than every timeout, SIGCONT;
#   kill-learner  SIGKILL the learner and resume it from its newest checkpoint (twice a run).
# At the end it checks: the run reached its episodes; metrics.csv has one row per update,
# 1..N, with no gap or duplicate; every update used exactly M̄ accepted transitions (none lost
# or counted twice: env_steps grows by the buffer size each row); no process of the run is
# left; no temporary file in the run directory, no lock file of its service. It prints one
# line with the faults by kind, updates, fragments and lost transitions, and exits non-zero if
# a check failed. Remote actors in a network namespace (and a veth fault) are not part of it.
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "chaos.sh: error: $*" >&2; exit 2; }
minutes=10 seed=1 work=runs/chaos
while [ $# -gt 0 ]; do
  case "$1" in
    --minutes) minutes="${2:?}"; shift 2 ;;
    --seed) seed="${2:?}"; shift 2 ;;
    --work) work="${2:?}"; shift 2 ;;
    -h|--help) sed -n 2,18p "$0"; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done
for v in "$minutes" "$seed"; do
  [[ "$v" =~ ^[0-9]+$ ]] && [ "$v" -ge 1 ] || die "--minutes and --seed must be numbers ≥ 1, got '$v'"
done

./deploy/setup-libtorch.sh
cargo build --release --locked -p learner -p actor
bin=$PWD/target/release
run="$work/run-s$seed"
rm -rf "$run" "$work/run-s$seed.out"
mkdir -p "$work"
service="swarmrl-chaos-$seed-$$"
# fast.toml does ~3000 episodes a minute here undisturbed.
episodes=$(( minutes * 3000 ))
# Timeouts short enough that every fault outlasts the one it is about.
sets=(--set run.heartbeat_ms=250 --set run.actor_timeout_s=3 --set run.stall_timeout_s=5
      --set run.no_learner_timeout_s=8 --set run.no_actor_timeout_s=10 --set run.checkpoint_every=5)
stop_actor_s=5   # > actor_timeout_s
stop_all_s=13    # > every timeout

RANDOM=$seed
start=$(date +%s)
log() { echo "chaos.sh [$(( $(date +%s) - start )) s]: $*" >&2; }
learner_pid="" actor_pids=("" "")
start_learner() { # fresh or --resume
  if [ "$1" = fresh ]; then
    "$bin/learner" --config deploy/fast.toml --episodes "$episodes" --seed "$seed" "${sets[@]}" \
      --spawn-actors 0 --min-actors 2 --service "$service" --out "$run" >>"$work/run-s$seed.out" 2>&1 &
  else
    "$bin/learner" --resume "$run" --episodes "$episodes" --spawn-actors 0 --min-actors 2 \
      --service "$service" >>"$work/run-s$seed.out" 2>&1 &
  fi
  learner_pid=$!
}
start_actor() { # id
  "$bin/actor" --id "$1" --service "$service" --config "$run/config.toml" \
    >>"$run/actor-$1.log" 2>&1 &
  actor_pids[$1]=$!
}
cleanup() {
  for p in "$learner_pid" "${actor_pids[@]}"; do
    [ -n "$p" ] && kill -CONT "$p" 2>/dev/null && kill -KILL "$p" 2>/dev/null || true
  done
}
trap cleanup EXIT

start_learner fresh
for _ in $(seq 100); do [ -f "$run/config.toml" ] && break; sleep 0.2; done
[ -f "$run/config.toml" ] || die "the learner did not start (see $work/run-s$seed.out)"
start_actor 0
start_actor 1

declare -A faults=([kill-actor]=0 [stop-actor]=0 [stop-all]=0 [kill-learner]=0)
learner_kills=0
alive() { kill -0 "$1" 2>/dev/null; }
while alive "$learner_pid"; do
  sleep $(( 15 + RANDOM % 16 ))
  alive "$learner_pid" || break
  # Restart actors that exited (one that found the learner gone for too long).
  for id in 0 1; do alive "${actor_pids[$id]}" || start_actor "$id"; done
  elapsed=$(( $(date +%s) - start ))
  # The two learner kills in the run's second and third quarter; the rest at random.
  if [ "$learner_kills" -lt 2 ] && [ "$elapsed" -gt $(( (learner_kills + 1) * minutes * 60 / 4 )) ]; then
    kind=kill-learner
  else
    kinds=(kill-actor stop-actor stop-all)
    kind=${kinds[$(( RANDOM % 3 ))]}
  fi
  id=$(( RANDOM % 2 ))
  log "$kind (actor $id if it is about one)"
  case "$kind" in
    kill-actor)
      kill -KILL "${actor_pids[$id]}" 2>/dev/null || true
      wait "${actor_pids[$id]}" 2>/dev/null || true
      sleep 1
      start_actor "$id" ;;
    stop-actor)
      kill -STOP "${actor_pids[$id]}" 2>/dev/null || true
      sleep "$stop_actor_s"
      kill -CONT "${actor_pids[$id]}" 2>/dev/null || true ;;
    stop-all)
      kill -STOP "$learner_pid" "${actor_pids[@]}" 2>/dev/null || true
      sleep "$stop_all_s"
      kill -CONT "$learner_pid" "${actor_pids[@]}" 2>/dev/null || true ;;
    kill-learner)
      kill -KILL "$learner_pid" 2>/dev/null || true
      wait "$learner_pid" 2>/dev/null || true
      learner_kills=$(( learner_kills + 1 ))
      sleep 1
      start_learner resume ;;
  esac
  faults[$kind]=$(( faults[$kind] + 1 ))
done
status=0
wait "$learner_pid" || status=$?
learner_pid=""
for id in 0 1; do wait "${actor_pids[$id]}" 2>/dev/null || true; actor_pids[$id]=""; done
trap - EXIT

# The checks.
failed=()
[ "$status" -eq 0 ] || failed+=("the last learner exited $status")
read -r updates last_episodes bad_rows lost < <(python3 - "$run/metrics.csv" "$run/config.toml" <<'EOF'
import csv, sys, tomllib
rows = list(csv.DictReader(open(sys.argv[1])))
buffer = tomllib.load(open(sys.argv[2], "rb"))["mahppo"]["buffer_size"]
updates = [int(r["update"]) for r in rows]
bad = sum(1 for i, u in enumerate(updates) if u != i + 1)
steps = [0] + [int(r["env_steps"]) for r in rows]
lost = sum(abs(b - a - buffer) for a, b in zip(steps, steps[1:]))
print(len(rows), rows[-1]["episodes"] if rows else 0, bad, lost)
EOF
)
[ "$last_episodes" -ge "$episodes" ] || failed+=("$last_episodes of $episodes episodes")
[ "$bad_rows" -eq 0 ] || failed+=("$bad_rows metrics.csv rows out of order, missing or repeated")
[ "$lost" -eq 0 ] || failed+=("$lost transitions lost or counted twice")
left=$(pgrep -f -- "--service $service" || true)
[ -z "$left" ] || failed+=("processes left: $left")
temporaries=$(find "$run" -name '.*.tmp-*' -o -name '.*.old-*' | head -5)
[ -z "$temporaries" ] || failed+=("temporary files left: $temporaries")
lockfile="${TMPDIR:-/tmp}/swarmrl-service-${service}.lock"
[ ! -e "$lockfile" ] || failed+=("the service's lock file is left: $lockfile")
# The last learner process's fragment counts (every learner process logs its own at its end).
counts=$(grep "fragments of this learner process" "$run/learner.log" | tail -1 \
  | sed -E 's/.*accepted=([0-9]+) stale=([0-9]+) rejected=([0-9]+) other_epoch=([0-9]+) not_member=([0-9]+).*/accepted \1, stale \2, rejected \3, of a dead learner \4, of non-members \5/')
summary="faults: kill-actor ${faults[kill-actor]}, stop-actor ${faults[stop-actor]}, stop-all ${faults[stop-all]}, kill-learner ${faults[kill-learner]}; updates $updates, episodes $last_episodes; fragments of the last learner process: ${counts:-none logged}; lost accepted transitions $lost; $(( $(date +%s) - start )) s"
if [ ${#failed[@]} -eq 0 ]; then
  echo "chaos.sh: passed: $summary"
else
  echo "chaos.sh: FAILED (${failed[*]}): $summary"
  exit 1
fi
