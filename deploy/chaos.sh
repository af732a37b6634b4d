#!/usr/bin/env bash
# ./deploy/chaos.sh [--minutes M] [--seed S] [--work DIR] [--local-only] [--bin DIR]
#
# A chaos soak (issue 32; not in CI): a deploy/fast.toml training run with a learner and two
# local actors over iceoryx2 and, as root, two remote actors over zenoh with TLS in another
# network namespace (joined to the learner's by a veth pair), sized to take about M minutes
# undisturbed (default 10), during which a schedule drawn from S (default 1) injects, every
# 15–30 s:
#   kill-actor    SIGKILL an actor (local or remote), restart it 1 s later;
#   stop-actor    SIGSTOP an actor for longer than the heartbeat timeout, then SIGCONT;
#   stop-all      SIGSTOP the learner and every actor for longer than every timeout, SIGCONT;
#   kill-learner  SIGKILL the learner and resume it from its newest checkpoint (twice a run);
#   link-down     take the veth down for longer than the heartbeat timeout, then up (root).
# At the end it checks: the run reached its episodes; metrics.csv has one row per update,
# 1..N, with no gap or duplicate; no update had fewer than M̄ accepted transitions (env_steps
# grows by at least the buffer size each row; more after a round topped up when an actor
# died, the excess dropped by the cut, and reported); the last learner took no
# fragment more from an actor process than that process says it sent (its heartbeats'
# counts); no process of the run is left; no temporary file in the run directory, no lock or
# zenoh file of the run in /tmp. It prints one line with the faults by kind, updates,
# fragments and lost transitions, and exits non-zero if a check failed. Without root (or with
# --local-only) the remote actors and the link fault are left out. --bin DIR runs the learner
# and actor binaries in DIR instead of building target/release (for a soak beside other builds).
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "chaos.sh: error: $*" >&2; exit 2; }
minutes=10 seed=1 work=runs/chaos remote=1 bin_dir=
while [ $# -gt 0 ]; do
  case "$1" in
    --minutes) minutes="${2:?}"; shift 2 ;;
    --seed) seed="${2:?}"; shift 2 ;;
    --work) work="${2:?}"; shift 2 ;;
    --local-only) remote=0; shift ;;
    --bin) bin_dir="${2:?}"; shift 2 ;;
    -h|--help) sed -n 2,23p "$0"; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done
for v in "$minutes" "$seed"; do
  [[ "$v" =~ ^[0-9]+$ ]] && [ "$v" -ge 1 ] || die "--minutes and --seed must be numbers ≥ 1, got '$v'"
done

if [ "$remote" = 1 ] && { [ "$(id -u)" != 0 ] || ! command -v ip >/dev/null; }; then
  echo "chaos.sh: not root (or no iproute2): local actors only, no link fault" >&2
  remote=0
fi
./deploy/setup-libtorch.sh
if [ -n "$bin_dir" ]; then
  bin=$(cd "$bin_dir" && pwd)
  for b in learner actor; do [ -x "$bin/$b" ] || die "--bin $bin_dir: no $b there"; done
elif [ "$remote" = 1 ]; then
  cargo build --release --locked -p learner -p actor --features remote
  bin=$PWD/target/release
else
  cargo build --release --locked -p learner -p actor
  bin=$PWD/target/release
fi
mkdir -p "$work"
work=$(cd "$work" && pwd)
run="$work/run-s$seed"
rm -rf "$run" "$work/run-s$seed.out"
service="swarmrl-chaos-$seed-$$"
# fast.toml does ~3000 episodes a minute here undisturbed.
episodes=$(( minutes * 3000 ))
# Timeouts short enough that every fault outlasts the one it is about.
sets=(--set run.heartbeat_ms=250 --set run.actor_timeout_s=3 --set run.stall_timeout_s=5
      --set run.no_learner_timeout_s=8 --set run.no_actor_timeout_s=10 --set run.checkpoint_every=5)
stop_actor_s=5   # > actor_timeout_s
stop_all_s=13    # > every timeout
link_down_s=5    # > actor_timeout_s (the learner declares the remote actors lost), < no_learner_timeout_s

# The network: the learner and its local actors in one namespace, the remote actors in
# another, a veth pair between them (10.215.x.0/24 on that pair only).
ns_l="" ns_a="" veth_a="" learner_ip="" listen=()
if [ "$remote" = 1 ]; then
  n=$(( $$ % 100000 ))
  ns_l="swrl-chaos-l-$n" ns_a="swrl-chaos-a-$n" veth_l="swcl$n" veth_a="swca$n"
  learner_ip="10.215.$(( n % 250 )).1" actor_ip="10.215.$(( n % 250 )).2"
  ip netns add "$ns_l"
  ip netns add "$ns_a"
  ip link add "$veth_l" netns "$ns_l" type veth peer name "$veth_a" netns "$ns_a"
  ip -n "$ns_l" addr add "$learner_ip/24" dev "$veth_l"
  ip -n "$ns_a" addr add "$actor_ip/24" dev "$veth_a"
  for pair in "$ns_l $veth_l" "$ns_a $veth_a"; do
    read -r ns dev <<<"$pair"
    ip -n "$ns" link set "$dev" up
    ip -n "$ns" link set lo up
  done
  listen=(--listen "tls/$learner_ip:7447" --tls)
fi
# Called with `&`: the function runs in a subshell, which `exec` replaces by the command (and
# `ip netns exec` execs it in turn), so $! is the process itself and a signal reaches it.
in_ns() { # ns command...
  if [ -n "$1" ]; then exec ip netns exec "$@"; else shift; exec "$@"; fi
}
local_ids=(0 1)
remote_ids=()
[ "$remote" = 1 ] && remote_ids=(10 11)
ids=("${local_ids[@]}" "${remote_ids[@]}")
min_actors=${#ids[@]}

RANDOM=$seed
start=$(date +%s)
log() { echo "chaos.sh [$(( $(date +%s) - start )) s]: $*" >&2; }
learner_pid="" learner_pids=()
declare -A actor_pids=()
start_learner() { # fresh or --resume
  if [ "$1" = fresh ]; then
    in_ns "$ns_l" "$bin/learner" --config deploy/fast.toml --episodes "$episodes" --seed "$seed" \
      "${sets[@]}" --spawn-actors 0 --min-actors "$min_actors" --service "$service" \
      "${listen[@]}" --out "$run" >>"$work/run-s$seed.out" 2>&1 &
  else
    in_ns "$ns_l" "$bin/learner" --resume "$run" --episodes "$episodes" --spawn-actors 0 \
      --min-actors "$min_actors" --service "$service" "${listen[@]}" \
      >>"$work/run-s$seed.out" 2>&1 &
  fi
  learner_pid=$!
  learner_pids+=("$learner_pid")
}
start_actor() { # id
  if [ "$1" -ge 10 ]; then
    in_ns "$ns_a" "$bin/actor" --id "$1" --service "$service" --config "$run/config.toml" \
      --connect "tls/$learner_ip:7447" --token "$run/token" --tls "$run/learner-cert.pem" \
      >>"$run/actor-$1.log" 2>&1 &
  else
    in_ns "$ns_l" "$bin/actor" --id "$1" --service "$service" --config "$run/config.toml" \
      >>"$run/actor-$1.log" 2>&1 &
  fi
  actor_pids[$1]=$!
}
cleanup() {
  for p in "$learner_pid" "${actor_pids[@]}"; do
    [ -n "$p" ] && kill -CONT "$p" 2>/dev/null && kill -KILL "$p" 2>/dev/null || true
  done
  # Deleting a namespace deletes the veth pair in it.
  for ns in "$ns_l" "$ns_a"; do [ -n "$ns" ] && ip netns del "$ns" 2>/dev/null || true; done
}
trap cleanup EXIT

start_learner fresh
for _ in $(seq 100); do
  [ -f "$run/config.toml" ] && { [ "$remote" = 0 ] || [ -f "$run/learner-cert.pem" ]; } && break
  sleep 0.2
done
[ -f "$run/config.toml" ] || die "the learner did not start (see $work/run-s$seed.out)"
for id in "${ids[@]}"; do start_actor "$id"; done

declare -A faults=([kill-actor]=0 [stop-actor]=0 [stop-all]=0 [kill-learner]=0 [link-down]=0)
kinds=(kill-actor stop-actor stop-all)
[ "$remote" = 1 ] && kinds+=(link-down)
learner_kills=0
alive() { kill -0 "$1" 2>/dev/null; }
# Between faults, actors that exited (one that found the learner gone for too long) are
# restarted within a second, as a supervisor (systemd, a cluster's) would.
supervise() { # seconds
  for _ in $(seq "$1"); do
    sleep 1
    alive "$learner_pid" || return 0
    for id in "${ids[@]}"; do alive "${actor_pids[$id]}" || start_actor "$id"; done
  done
}
while alive "$learner_pid"; do
  supervise $(( 15 + RANDOM % 16 ))
  alive "$learner_pid" || break
  elapsed=$(( $(date +%s) - start ))
  # The two learner kills in the run's second and third quarter; the rest at random.
  if [ "$learner_kills" -lt 2 ] && [ "$elapsed" -gt $(( (learner_kills + 1) * minutes * 60 / 4 )) ]; then
    kind=kill-learner
  else
    kind=${kinds[$(( RANDOM % ${#kinds[@]} ))]}
  fi
  id=${ids[$(( RANDOM % ${#ids[@]} ))]}
  case "$kind" in kill-actor|stop-actor) log "$kind: actor $id" ;; *) log "$kind" ;; esac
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
    link-down)
      ip -n "$ns_a" link set "$veth_a" down
      sleep "$link_down_s"
      ip -n "$ns_a" link set "$veth_a" up ;;
  esac
  faults[$kind]=$(( faults[$kind] + 1 ))
done
status=0
wait "$learner_pid" || status=$?
learner_pid=""
for id in "${ids[@]}"; do wait "${actor_pids[$id]}" 2>/dev/null || true; actor_pids[$id]=""; done

# The checks.
failed=()
[ "$status" -eq 0 ] || failed+=("the last learner exited $status")
# env_steps counts every row a round collected: at least M̄, more after a top-up (a round
# short of rows when an actor died is completed by the others, whose order may overshoot;
# the cut drops the excess by design). Fewer than M̄ would be accepted rows lost.
read -r updates last_episodes bad_rows lost beyond topped < <(python3 - "$run/metrics.csv" "$run/config.toml" <<'EOF'
import csv, sys, tomllib
rows = list(csv.DictReader(open(sys.argv[1])))
buffer = tomllib.load(open(sys.argv[2], "rb"))["mahppo"]["buffer_size"]
updates = [int(r["update"]) for r in rows]
bad = sum(1 for i, u in enumerate(updates) if u != i + 1)
steps = [0] + [int(r["env_steps"]) for r in rows]
grown = [b - a for a, b in zip(steps, steps[1:])]
lost = sum(max(0, buffer - g) for g in grown)
beyond = sum(max(0, g - buffer) for g in grown)
topped = sum(1 for g in grown if g > buffer)
print(len(rows), rows[-1]["episodes"] if rows else 0, bad, lost, beyond, topped)
EOF
)
[ "$last_episodes" -ge "$episodes" ] || failed+=("$last_episodes of $episodes episodes")
[ "$bad_rows" -eq 0 ] || failed+=("$bad_rows metrics.csv rows out of order, missing or repeated")
[ "$lost" -eq 0 ] || failed+=("$lost accepted transitions lost (updates with fewer than M̄)")
sleep 1
left=$(pgrep -f -- "--service $service" || true)
[ -z "$left" ] || failed+=("processes left: $left")
temporaries=$(find "$run" -name '.*.tmp-*' -o -name '.*.old-*' -o -name '*.tmp' | head -5)
[ -z "$temporaries" ] || failed+=("temporary files left: $temporaries")
lockfile="${TMPDIR:-/tmp}/swarmrl-service-${service}.lock"
[ ! -e "$lockfile" ] || failed+=("the service's lock file is left: $lockfile")
# zenoh's user dictionaries are named by the learner's pid: none of this run's may be left.
dictionaries=$(for pid in "${learner_pids[@]}"; do
  ls "${TMPDIR:-/tmp}"/swarmrl-zenoh-users-"$pid"-* 2>/dev/null || true; done)
[ -z "$dictionaries" ] || failed+=("zenoh user dictionaries left: $dictionaries")
# The last learner process's fragment counts (every learner process logs its own at its end),
# reconciled against its actors' counts.
line=$(grep "fragments of this learner process" "$run/learner.log" | tail -1 || true)
field() { sed -nE "s/.*[ ]$1=([0-9]+).*/\1/p" <<<"$line"; }
surplus=$(field surplus)
[ "${surplus:-1}" -eq 0 ] || failed+=("${surplus:-an unknown number of} fragments taken beyond what their actors sent")
counts="accepted $(field accepted), stale $(field stale), rejected $(field rejected), of a dead learner $(field other_epoch), of non-members $(field not_member); against the counts of $(field actor_processes) actor processes: sent $(field sent_by_actors), taken $(field received_of_them), surplus ${surplus:-?}, missing $(field missing)"
trap - EXIT
cleanup
actors="${#local_ids[@]} local"
[ "$remote" = 1 ] && actors+=" + ${#remote_ids[@]} remote over TLS"
summary="actors: $actors; faults: kill-actor ${faults[kill-actor]}, stop-actor ${faults[stop-actor]}, stop-all ${faults[stop-all]}, kill-learner ${faults[kill-learner]}, link-down ${faults[link-down]}; updates $updates, episodes $last_episodes; fragments of the last learner process: $counts; lost accepted transitions $lost ($beyond rows beyond M̄ in $topped topped-up rounds, dropped by the cut); $(( $(date +%s) - start )) s"
if [ ${#failed[@]} -eq 0 ]; then
  echo "chaos.sh: passed: $summary"
else
  echo "chaos.sh: FAILED (${failed[*]}): $summary"
  exit 1
fi
