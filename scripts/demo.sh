#!/usr/bin/env bash
# One command from a bare clone to the demo: creates .venv, installs stereotrack with the synthetic
# scenes (no torch, no weights: the classical CPU tracker), runs `stereotrack demo` (extra
# arguments are passed on, e.g. scripts/demo.sh --scenarios apple --frames 10).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/_venv.sh
venv_setup
venv_install demo -e ".[sim]"
exec "$VENV/bin/stereotrack" demo "$@"
