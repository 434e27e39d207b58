#!/usr/bin/env bash
# Sets up VolRay on a fresh machine: a Python >= 3.11 virtual environment in .venv with the
# runtime requirements (--dev adds tests, benchmarks and bpy), and Mesa's EGL for headless GL.
set -euo pipefail
cd "$(dirname "$0")/.."

requirements=requirements.txt
[ "${1:-}" = "--dev" ] && requirements=requirements-dev.txt

find_python() {
    for candidate in "${PYTHON:-}" python3.13 "$(pyenv root 2>/dev/null)/versions/3.13.0/bin/python" python3; do
        [ -n "$candidate" ] || continue
        if command -v "$candidate" >/dev/null 2>&1 &&
           "$candidate" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
            echo "$candidate"; return
        fi
    done
    echo "error: no Python >= 3.11 found; set PYTHON=/path/to/python3.13" >&2
    exit 1
}

# Headless OpenGL needs libEGL and a Mesa driver (llvmpipe when there is no GPU).
if [ "$(uname)" = "Linux" ] && ! ldconfig -p 2>/dev/null | grep -q 'libEGL\.so'; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        apt-get update -qq && apt-get install -y -qq libegl1 libgl1-mesa-dri libgles2 >/dev/null
    else
        echo "warning: libEGL not found; install Mesa's EGL (e.g. apt-get install libegl1 libgl1-mesa-dri)" >&2
    fi
fi

if [ ! -x .venv/bin/python ]; then
    "$(find_python)" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r "$requirements"
echo "VolRay is set up in .venv ($(.venv/bin/python --version))"
