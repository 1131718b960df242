#!/usr/bin/env bash
# One command from a bare clone to the full check: creates .venv (or $VENV), installs everything the
# tests use (torch CPU build pinned first: an open range pulls a multi-GB CUDA build), then lint,
# format check, type check and the whole test suite. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/_venv.sh
venv_setup
venv_install torch "torch==2.13.0" "transformers==5.27.1"
venv_install test -e ".[dev,models,sim,mesh,viewer,realsense,ros,foxglove,ray,video]"
export PATH="$VENV/bin:$PATH"
ruff check src tests benchmarks
ruff format --check src tests benchmarks
mypy  # config in pyproject.toml: the whole package, strict on the bottom layer
python -m pytest -q "$@"
