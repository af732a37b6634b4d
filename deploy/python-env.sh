#!/usr/bin/env bash
# Makes the Python test environment: a virtualenv in the git-ignored .venv/ with PyTorch (the
# torch 2.13.0 wheel setup-libtorch.sh already downloaded, and its dependencies from PyPI),
# safetensors, tensorboard, numpy, gymnasium, pettingzoo, TorchRL and its tensordict (pinned to
# releases that install beside torch 2.13.0 without replacing it) and pytest, then installs this
# checkout's Python package (`pip install ./python`: maturin from PyPI builds the Rust
# extension, ~1.5 min the first time, seconds after). The requirements are installed once;
# the package every time, so the venv always holds the current source.
# Prints the venv's python on stdout. About 3 min and 5 GB the first time.
# SWARMRL_PYTHON_BUILD=test (deploy/test.sh) builds the package unoptimised but for the env
# itself, sharing the test build's compiled dependencies; otherwise it is a release build.
# `--requirements-only` makes the venv and its requirements and stops (prints nothing):
# deploy/test.sh runs it in the background while cargo builds.
set -euo pipefail
only_requirements=""
case "${1:-}" in
  "") ;;
  --requirements-only) only_requirements=1 ;;
  *) echo "python-env: error: unknown argument '$1' (only --requirements-only)" >&2; exit 2 ;;
esac
cd "$(dirname "$0")/.."

venv=.venv
python_bin="$venv/bin/python"
requirements=(torch==2.13.0 safetensors==0.8.0 tensorboard==2.22.0 numpy==2.4.6
  gymnasium==1.4.0 pettingzoo==1.28.0 torchrl==0.14.1 tensordict==0.14.3 pytest==9.2.0)
stamp="$venv/.swarmrl-requirements"
if ! { [ -x "$python_bin" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "${requirements[*]}" ]; }; then
  command -v python3 >/dev/null || { echo "python-env: error: python3 is needed" >&2; exit 1; }
  echo "python-env: creating $venv with ${requirements[*]} (minutes, the first time)" >&2
  rm -rf "$venv"
  python3 -m venv "$venv" >&2
  # --no-compile: no bytecode for the thousands of modules of torch's wheel up front (minutes of
  # CPU beside the test build); Python compiles the few it imports when it imports them.
  "$python_bin" -m pip install --quiet --disable-pip-version-check --no-compile \
    --find-links .libtorch-cache "${requirements[@]}" >&2 \
    || { echo "python-env: error: pip install failed (is PyPI reachable? see above)" >&2; exit 1; }
  echo "${requirements[*]}" >"$stamp"
fi
[ -z "$only_requirements" ] || exit 0
echo "python-env: installing ./python (the swarmrl package) into $venv" >&2
if [ "${SWARMRL_PYTHON_BUILD:-}" = test ]; then
  # deploy/test.sh: python/Cargo.toml's dev profile, into the Rust workspace's target/, whose
  # test build compiled the dependencies both share (a release build of its own took ~1.5 min).
  export MATURIN_PEP517_ARGS="--profile dev" CARGO_TARGET_DIR="$PWD/target"
fi
"$python_bin" -m pip install --quiet --disable-pip-version-check --no-deps --force-reinstall \
  ./python >&2 \
  || { echo "python-env: error: pip install ./python failed (see above)" >&2; exit 1; }
echo "$python_bin"
