#!/usr/bin/env bash
# ./deploy/remote-actors.sh HOST N RUN_DIR LEARNER_ENDPOINT [actor args...]
#
# Builds the actor on HOST (over ssh) and starts N actors there that join the learner of
# RUN_DIR over zenoh. The learner must be running with `--listen` (e.g.
# `learner --listen tcp/0.0.0.0:7447 --service NAME ...`); LEARNER_ENDPOINT is how HOST reaches
# it, e.g. tcp/learner-host:7447. Across an untrusted network, start the learner with
# `--listen tls/0.0.0.0:7447 --tls` and give a tls/ endpoint: the learner's certificate
# (RUN_DIR/learner-cert.pem) is copied too and pinned by the actors (`actor --tls`).
#
# What it does:
#   1. copies RUN_DIR/config.toml and RUN_DIR/token (mode 0600), and for a tls/ endpoint
#      RUN_DIR/learner-cert.pem, to HOST:$REMOTE_DIR/run-<name>/;
#   2. on HOST, in $REMOTE_DIR (a checkout of this repository, default ~/swarmrl):
#      ./deploy/setup-libtorch.sh && cargo build --release -p actor --features remote;
#   3. starts actors with ids $FIRST_ID.. (default 100, distinct from the learner's spawned
#      ones) under nohup, logs in run-<name>/actor-<id>.log on HOST.
# The service name is read from RUN_DIR/learner.log (the learner prints it), or SERVICE=...
# Extra arguments go to every actor (e.g. --envs 8).
set -euo pipefail

usage() { sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//'; }
if [[ ${1:-} == -h || ${1:-} == --help ]]; then usage; exit 0; fi
if [[ $# -lt 4 ]]; then usage >&2; exit 2; fi
host=$1 n=$2 run=$3 endpoint=$4
shift 4
remote_dir=${REMOTE_DIR:-swarmrl}
first=${FIRST_ID:-100}
[[ $n =~ ^[0-9]+$ && $n -ge 1 ]] || { echo "remote-actors: N must be a number ≥ 1, got '$n'" >&2; exit 2; }
for f in config.toml token; do
    [[ -f $run/$f ]] || { echo "remote-actors: $run/$f not found (is the learner running with --listen?)" >&2; exit 1; }
done
service=${SERVICE:-$(grep -o 'service=[^ ]*' "$run/learner.log" 2>/dev/null | head -1 | cut -d= -f2 || true)}
[[ -n $service ]] || { echo "remote-actors: cannot find the service name in $run/learner.log; give SERVICE=..." >&2; exit 1; }
name=$(basename "$run")
dest="$remote_dir/run-$name"

ssh "$host" "mkdir -p '$dest' && chmod 700 '$dest'"
scp -q "$run/config.toml" "$host:$dest/config.toml"
scp -q -p "$run/token" "$host:$dest/token"
tls=""
if [[ $endpoint == tls/* ]]; then
    [[ -f $run/learner-cert.pem ]] || { echo "remote-actors: $endpoint is TLS, but $run/learner-cert.pem is not there (is the learner running with --tls?)" >&2; exit 1; }
    scp -q -p "$run/learner-cert.pem" "$host:$dest/learner-cert.pem"
    tls=" --tls '$dest/learner-cert.pem'"
fi
ssh "$host" "chmod 600 '$dest/token' && cd '$remote_dir' && ./deploy/setup-libtorch.sh >/dev/null && cargo build --release --locked -p actor --features remote"
extra=$(printf ' %q' "$@")
for ((i = 0; i < n; i++)); do
    id=$((first + i))
    ssh "$host" "cd '$remote_dir' && nohup target/release/actor --id $id --service '$service' \
        --connect '$endpoint' --token '$dest/token' --config '$dest/config.toml'$tls$extra \
        > '$dest/actor-$id.log' 2>&1 < /dev/null &"
    echo "remote-actors: actor $id started on $host (log $dest/actor-$id.log)"
done
