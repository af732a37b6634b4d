#!/usr/bin/env bash
# Cost at scale (issue 41, part 4): runs the criterion bench mahppo/benches/scale.rs (the paper's
# networks, fast.toml and entity.toml at every scenario of deploy/scale/: env, act and update
# speed, parameters, memory) and writes docs/results/scale/cost.json and cost.svg from it
# (deploy/scale_cost.py). Run it on an idle machine (about 15 minutes on 2 cores; 20 with the m64 training below), since its
# figures are times. Arguments go to the bench (e.g. a criterion filter).
#   SWARMRL_SCALE_CASES=entity/m64,fast/m3   only these cases (config/scenario)
#   SWARMRL_SCALE_MAX_UPDATE_S=3             updates slower than this are timed once, not sampled
set -euo pipefail
cd "$(dirname "$0")/.."
out="${SWARMRL_SCALE_OUT:-docs/results/scale}"
./deploy/setup-libtorch.sh >&2
target="${CARGO_TARGET_DIR:-target}"
rm -f "$target/criterion/scale.json"
cargo bench --locked -p mahppo --bench scale -- "$@"
python3 deploy/scale_cost.py "$target/criterion" "$out"

# With SWARMRL_SCALE_TRAIN_M64=1, whether m64 trains: the learner (release build) and 2 actors
# run 3 updates of entity.toml at m64 (68 episodes; minutes each: see cost.md); the largest resident
# set among them (RUSAGE_CHILDREN: the learner's, unless an actor's is larger) and each
# update's seconds from its metrics.csv go to m64-run.json.
[ "${SWARMRL_SCALE_TRAIN_M64:-0}" = 1 ] || exit 0
cargo build --release --locked -p learner -p actor
run="$(mktemp -d "${TMPDIR:-/tmp}/swarmrl-m64.XXXXXX")"
trap 'rm -rf "$run"' EXIT
python3 - "$run/run" "$out/m64-run.json" <<'PY'
import csv, json, resource, subprocess, sys, time
run, path = sys.argv[1], sys.argv[2]
command = ["target/release/learner", "--config", "deploy/entity.toml",
           "--config", "deploy/scale/m64.toml", "--spawn-actors", "2", "--episodes", "68"]
start = time.time()
subprocess.run(command + ["--out", run], check=True)
wall = time.time() - start
rows = list(csv.DictReader(open(f"{run}/metrics.csv")))
record = {
    "about": "Written by deploy/scale-cost.sh: " + " ".join(command) + " --out DIR",
    "updates": len(rows),
    "update_s": [float(r["update_s"]) for r in rows],
    "gather_s": [float(r["gather_s"]) for r in rows],
    "max_rss_bytes": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024,
    "wall_s": wall,
}
with open(path, "w") as f:
    json.dump(record, f, indent=1)
    f.write("\n")
print(f"scale-cost: {path}: {len(rows)} updates, max RSS {record['max_rss_bytes'] / 2**30:.2f} GiB")
PY
