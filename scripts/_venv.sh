# Shared by demo.sh and test.sh: find Python >= 3.10, create $VENV (default .venv) once, and install
# the requested pip arguments only when they (or pyproject.toml) changed since the last install.
set -euo pipefail
VENV="${VENV:-.venv}"
case "$VENV" in /*) ;; *) VENV="$PWD/$VENV" ;; esac  # absolute: tests run commands from other folders

find_python() {
  for py in "${PYTHON:-}" python3.13 python3.12 python3.11 python3.10 python3; do
    [ -n "$py" ] || continue
    if command -v "$py" >/dev/null 2>&1 &&
      "$py" -c 'import sys; sys.exit(sys.version_info < (3, 10))' 2>/dev/null; then
      echo "$py"
      return 0
    fi
  done
  echo "error: stereotrack needs Python >= 3.10 (set PYTHON=/path/to/python3.x)" >&2
  return 1
}

venv_setup() {
  if [ ! -x "$VENV/bin/python" ]; then
    local py
    py="$(find_python)"
    echo "creating $VENV with $($py --version)" >&2
    "$py" -m venv "$VENV"
    "$VENV/bin/python" -m pip install -q --upgrade pip
  fi
}

# venv_install NAME ARGS...: pip install ARGS unless the same ARGS + pyproject.toml were installed.
venv_install() {
  local name="$1"
  shift
  local stamp="$VENV/.stereotrack-$name"
  local want
  want="$(printf '%s\n' "$@"; cat pyproject.toml)"
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    return 0
  fi
  echo "installing into $VENV: $*" >&2
  "$VENV/bin/python" -m pip install -q "$@"
  printf '%s' "$want" >"$stamp"
}
