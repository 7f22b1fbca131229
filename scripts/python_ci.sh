#!/usr/bin/env bash
# The Python front's tests (README, "Python"), as .ci/run runs them after `cargo test --release`:
# a fresh virtual environment in target/python-venv, the pinned build and test tools from PyPI,
# `pip install ./python` (maturin builds the extension into this workspace's target/ with the
# release profile, so the moirl crate the Rust tests compiled is reused, not rebuilt), then
# pytest on python/tests (which also runs target/release/moirl against the module). Needs
# python3 ≥ 3.9 with venv and pip, and PyPI.
set -euo pipefail
cd "$(dirname "$0")/.."
start=$SECONDS
python=${PYTHON:-python3}
venv=target/python-venv
rm -rf "$venv"
"$python" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    maturin==1.16.0 numpy==2.4.6 pytest==9.2.0
# maturin runs cargo: the venv's bin first on PATH, the workspace's target dir
PATH="$PWD/$venv/bin:$PATH" CARGO_TARGET_DIR="$PWD/target" \
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-build-isolation ./python
"$venv/bin/python" -m pytest -q python/tests
echo "python tests: $((SECONDS - start)) s (venv, build, tests)"
