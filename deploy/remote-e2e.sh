#!/usr/bin/env bash
# ./deploy/remote-e2e.sh [--episodes E] [--work DIR]
#
# Issue 13's end-to-end figure: the default run (the paper's configuration, E episodes,
# default 2000) three ways, back to back, on the release binaries:
#   ipc       learner + 2 actors over iceoryx2 (what ./deploy/local.sh 2 runs);
#   remote    the learner in one network namespace with no local actor, 2 actors in another
#             over zenoh (TCP across a veth pair);
#   mixed     the learner with 2 local iceoryx2 actors + 4 remote actors over zenoh.
# Prints each run's wall time (learner start to exit) and its mean samples/s. Needs root (ip
# netns); the namespaces and the veth pair (10.214.0.0/24, nothing else is reachable) are
# removed on exit, even on failure. Run directories stay in DIR (default runs/remote-e2e).
set -euo pipefail
cd "$(dirname "$0")/.."

episodes=2000 work=runs/remote-e2e
while [ $# -gt 0 ]; do
  case "$1" in
    --episodes) episodes="${2:?}"; shift 2 ;;
    --work) work="${2:?}"; shift 2 ;;
    -h|--help) sed -n 2,13p "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "remote-e2e: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
[ "$(id -u)" = 0 ] || { echo "remote-e2e: needs root (ip netns)" >&2; exit 1; }
command -v ip >/dev/null || { echo "remote-e2e: needs iproute2 (ip)" >&2; exit 1; }

./deploy/setup-libtorch.sh
cargo build --release --locked -p learner -p actor --features remote
bin="$PWD/target/release"
rm -rf "$work" && mkdir -p "$work"
work="$(cd "$work" && pwd)"

ln="swe2e-l-$$" an="swe2e-a-$$" lip=10.214.0.1 aip=10.214.0.2
# The processes this script started (learners and remote actors; a learner ends the actors it
# spawned itself): only these are ended on exit, never whatever else matches a pattern.
started=()
cleanup() {
  local p
  for p in "${started[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  for _ in $(seq 100); do
    local alive=0
    for p in "${started[@]}"; do kill -0 "$p" 2>/dev/null && alive=1; done
    [ "$alive" = 0 ] && break
    sleep 0.1
  done
  for p in "${started[@]}"; do kill -KILL "$p" 2>/dev/null || true; done
  ip netns del "$ln" 2>/dev/null || true
  ip netns del "$an" 2>/dev/null || true
}
trap cleanup EXIT
ip netns add "$ln" && ip netns add "$an"
ip link add "swl$$" netns "$ln" type veth peer name "swa$$" netns "$an"
ip -n "$ln" addr add "$lip/24" dev "swl$$" && ip -n "$an" addr add "$aip/24" dev "swa$$"
for ns in "$ln" "$an"; do ip -n "$ns" link set lo up; done
ip -n "$ln" link set "swl$$" up && ip -n "$an" link set "swa$$" up

printf '[mahppo]\nepisodes = %s\n' "$episodes" >"$work/config.toml"
mean_samples() { awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == "samples_per_s") c = i; next }
  { s += $c; n++ } END { printf "%.0f", s / n }' "$1/metrics.csv"; }

# run NAME LOCAL REMOTE: one training run, its wall time in seconds on stdout's last line.
run() {
  local name="$1" local_actors="$2" remote_actors="$3" dir="$work/$1" i pids=()
  local service="swarmrl-e2e-$$-$name" listen=()
  [ "$remote_actors" -gt 0 ] && listen=(--listen "tcp/$lip:7447")
  local start end
  start=$(date +%s.%N)
  ip netns exec "$ln" "$bin/learner" --spawn-actors "$local_actors" \
    --min-actors $((local_actors + remote_actors)) --service "$service" "${listen[@]}" \
    --config "$work/config.toml" --out "$dir" --no-tensorboard >"$dir.out" 2>&1 &
  local learner=$!
  started+=("$learner")
  if [ "$remote_actors" -gt 0 ]; then
    for _ in $(seq 300); do [ -f "$dir/token" ] && [ -f "$dir/config.toml" ] && break; sleep 0.1; done
    for ((i = 0; i < remote_actors; i++)); do
      ip netns exec "$an" "$bin/actor" --id $((100 + i)) --service "$service" \
        --connect "tcp/$lip:7447" --token "$dir/token" --config "$dir/config.toml" \
        >"$dir.actor-$i.log" 2>&1 &
      pids+=($!)
      started+=($!)
    done
  fi
  wait "$learner" || { echo "remote-e2e: $name: the learner failed (see $dir.out)" >&2; exit 1; }
  end=$(date +%s.%N)
  for p in "${pids[@]}"; do wait "$p" || true; done
  printf '%-8s %d local + %d remote actors: %6.1f s wall, %s samples/s (mean over updates), %s updates\n' \
    "$name" "$local_actors" "$remote_actors" "$(awk -v a="$start" -v b="$end" 'BEGIN { print b - a }')" \
    "$(mean_samples "$dir")" "$(($(wc -l <"$dir/metrics.csv") - 1))"
}

run ipc 2 0
run remote 0 2
run mixed 2 4
