#!/usr/bin/env bash
# Makes the Python test environment: a virtualenv in the git-ignored .venv/ with PyTorch (the
# torch 2.13.0 wheel setup-libtorch.sh already downloaded, and its dependencies from PyPI),
# safetensors, tensorboard and numpy. Idempotent: does nothing when .venv/ has them.
# Prints the venv's python on stdout. About 1.5 min and 5 GB the first time.
set -euo pipefail
cd "$(dirname "$0")/.."

venv=.venv
python_bin="$venv/bin/python"
requirements=(torch==2.13.0 safetensors==0.8.0 tensorboard==2.22.0 numpy==2.4.6)
stamp="$venv/.swarmrl-requirements"
if [ -x "$python_bin" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "${requirements[*]}" ]; then
  echo "$python_bin"
  exit 0
fi
command -v python3 >/dev/null || { echo "python-env: error: python3 is needed" >&2; exit 1; }
echo "python-env: creating $venv with ${requirements[*]} (about 1.5 min the first time)" >&2
rm -rf "$venv"
python3 -m venv "$venv" >&2
"$python_bin" -m pip install --quiet --disable-pip-version-check \
  --find-links .libtorch-cache "${requirements[@]}" >&2 \
  || { echo "python-env: error: pip install failed (is PyPI reachable? see above)" >&2; exit 1; }
echo "${requirements[*]}" >"$stamp"
echo "$python_bin"
