#!/usr/bin/env bash
# Sets up what the tests need and runs every test of the workspace (the README's test command;
# .ci/run calls exactly this). One build profile (dev, dependencies optimised) for all tests.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v cargo >/dev/null 2>&1; then
  echo "error: cargo not found; install the Rust toolchain (https://rustup.rs)" >&2
  exit 1
fi

# shared/ (SPEC.md, golden.json) sits beside the repository; the golden tests read it.
if [ ! -f ../shared/reference/golden.json ]; then
  echo "error: ../shared/reference/golden.json not found beside the repository" >&2
  exit 1
fi

# Each stage's time on stderr, so a slow stage shows itself (docs/build-times.md).
start=$(date +%s) last=$(date +%s)
took() {
  local now; now=$(date +%s)
  echo "test.sh: $1: $((now - last)) s (total $((now - start)) s)" >&2
  last=$now
}

# The tests across network namespaces need iproute2's `ip` (and root, which CI has); under
# CI=true a test that cannot run fails, so install it where it is missing and we may.
if ! command -v ip >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "test.sh: installing iproute2 (the network-namespace tests need ip)" >&2
  (apt-get update -qq && apt-get install -y -qq iproute2) >&2 \
    || echo "test.sh: warning: could not install iproute2" >&2
fi

# The Python package (python/) is built in its dev profile into target/, reusing what the test
# build compiled (deploy/python-env.sh; a release build of its own took ~1.5 min here).
export SWARMRL_PYTHON_BUILD=test

# libtorch for the mahppo crate (idempotent; ~10 s and ~500 MB the first time).
./deploy/setup-libtorch.sh
took "libtorch"

# The Python test environment's requirements (downloading and unpacking wheels) install in the
# background while cargo builds; its log is shown if it fails.
venv_log="$(mktemp)"
# At the lowest priority: the build keeps both cores busy, and pip then takes only what it
# leaves idle (it used to slow the build by minutes).
nice -n 19 ./deploy/python-env.sh --requirements-only >"$venv_log" 2>&1 &
venv_pid=$!
trap 'kill "$venv_pid" 2>/dev/null || true; rm -f "$venv_log"' EXIT

# Build every test, example and benchmark first ("$@" goes to the build, e.g. --timings).
# The examples are built as the programs some tests run (not as tests: --all-targets would).
cargo test --workspace --locked --no-run "$@"
cargo test --workspace --locked --benches --no-run
took "the test build"

# Then two streams side by side, since the whole-loop tests (multi-process runs, SIGKILLs,
# zenoh across namespaces: about 3 min) keep only about 1.2 of the 2 cores busy:
# * every crate's `integration` test target, the whole-loop one among them, in the background
#   (its own process group, so an early failure here stops it), its output shown at the end;
# * here, the other test targets (found by cargo metadata, so a new one runs without being
#   listed), the unit, binary and doc tests, every benchmark once as a smoke test (criterion's
#   test mode, no timing), the README's commands and the Python package.
integration_log="$(mktemp)"
setsid cargo test --workspace --locked --test integration >"$integration_log" 2>&1 &
integration_pid=$!
trap 'kill -- -"$integration_pid" 2>/dev/null || true; kill "$venv_pid" 2>/dev/null || true
      rm -f "$venv_log" "$integration_log"' EXIT
other_tests=()
while read -r name; do other_tests+=(--test "$name"); done < <(
  cargo metadata --no-deps --locked --format-version 1 | python3 -c '
import json, sys
names = {t["name"] for p in json.load(sys.stdin)["packages"] for t in p["targets"]
         if t["kind"] == ["test"] and t["name"] != "integration"}
print("\n".join(sorted(names)))')
cargo test --workspace --locked --lib --bins --benches "${other_tests[@]}"
cargo test --workspace --locked --doc
took "the unit, doc and other tests and the benchmarks' smoke test"
if ! wait "$venv_pid"; then
  cat "$venv_log" >&2
  echo "test.sh: error: making the Python test environment failed (its log is above)" >&2
  exit 1
fi
cat "$venv_log" >&2
took "waiting for the Python environment"
# The checker of every quoted figure (deploy/quotes.py; results.sh --check runs it below), and
# the peers page's table maker (deploy/peers_table.py).
python3 -m unittest -v deploy/test_quotes.py deploy/test_peers_table.py
# Every command the README shows, in a cheap form (test build, a tiny run).
./deploy/readme-commands.sh
took "the README's commands"
# The Python package (python/): its tests, the example and a short benchmark, in the
# virtualenv deploy/python-env.sh makes (readme-commands.sh made it already).
python_bin="$(./deploy/python-env.sh)"
"$python_bin" -m pytest -q python/tests
"$python_bin" python/examples/random_rollout.py
"$python_bin" python/bench/bench_steps.py --seconds 0.2
took "the Python package"

# The integration tests that ran beside all this: their output, and their verdict.
integration_status=0
wait "$integration_pid" || integration_status=$?
cat "$integration_log"
took "waiting for the integration tests"
if [ "$integration_status" != 0 ]; then
  echo "test.sh: error: the integration tests failed (exit $integration_status; output above)" >&2
  exit 1
fi
