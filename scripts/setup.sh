#!/usr/bin/env bash
# Sets up teleop-drake on a fresh machine: finds a Python >= 3.12, makes .venv,
# installs the package with its test extra. Drake 1.58 has wheels for
# Python >= 3.12 only.
#
# The Python is, in this order: $PYTHON if set; python3.14, python3.13,
# python3.12, python3 on PATH if they actually run (pyenv shims for versions
# that are not selected do not); the newest of pyenv's versions if pyenv is
# there. Re-running is cheap: nothing is reinstalled unless pyproject.toml changed.
set -euo pipefail
cd "$(dirname "$0")/.."

is_recent_python() {
    "$1" -c 'import sys, venv; sys.exit(0 if sys.version_info >= (3, 12) else 1)' >/dev/null 2>&1
}

find_python() {
    if [ -n "${PYTHON:-}" ]; then
        if is_recent_python "$PYTHON"; then echo "$PYTHON"; return 0; fi
        echo "setup: PYTHON=$PYTHON is not a working Python >= 3.12 with venv" >&2
        return 1
    fi
    local candidate
    for candidate in python3.14 python3.13 python3.12 python3; do
        if command -v "$candidate" >/dev/null 2>&1 && is_recent_python "$candidate"; then
            command -v "$candidate"; return 0
        fi
    done
    if command -v pyenv >/dev/null 2>&1; then
        local root version
        root="$(pyenv root)"
        for version in $(pyenv versions --bare 2>/dev/null | sort -rV); do
            candidate="$root/versions/$version/bin/python"
            if [ -x "$candidate" ] && is_recent_python "$candidate"; then echo "$candidate"; return 0; fi
        done
    fi
    return 1
}

stamp=".venv/.teleop-drake-installed"
wanted="$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -d' ' -f1)"
if [ -x .venv/bin/python ] && is_recent_python .venv/bin/python && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$wanted" ]; then
    exit 0
fi

if [ -x .venv/bin/python ] && is_recent_python .venv/bin/python; then
    # Keep a working venv; only bring its packages up to date.
    .venv/bin/python -m pip install --quiet -e '.[test]'
    echo "$wanted" > "$stamp"
    echo "setup: updated .venv"
    exit 0
fi

if ! python="$(find_python)"; then
    cat >&2 <<'MSG'
setup: no Python >= 3.12 found. Drake 1.58 needs Python 3.12 or newer.
  Debian 13 / Ubuntu 24.04:  sudo apt-get install python3 python3-venv
  Debian 12:                 install Python 3.12+ with pyenv (https://github.com/pyenv/pyenv)
  or point to one:           make PYTHON=/path/to/python3.12 run
MSG
    exit 1
fi
echo "setup: using $python ($("$python" --version 2>&1))"
rm -rf .venv
"$python" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e '.[test]'
echo "$wanted" > "$stamp"
echo "setup: installed into .venv"
