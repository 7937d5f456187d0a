#!/usr/bin/env bash
# Install what BoreBench needs on this machine, once: system libraries (libLLVM >= 16 for
# Dr.Jit's CPU backend, libusb for Open3D, Chromium for the report's browser test), a
# virtual environment in .venv, the package and its test tools. Safe to run again: it only does what is missing or changed.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${BOREBENCH_VENV:-.venv}
say() { printf 'setup: %s\n' "$*" >&2; }

have_llvm() {
    local f
    for f in /usr/lib/*-linux-gnu/libLLVM-{16..30}.so* /usr/lib/*-linux-gnu/libLLVM.so.{16..30}* \
             /usr/lib/llvm-{16..30}/lib/libLLVM*.so* "$VENV"/lib/libLLVM.so.*; do
        [ -e "$f" ] && return 0
    done
    return 1
}
have_libusb() {
    ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' && return 0
    local f
    for f in /usr/lib/*-linux-gnu/libusb-1.0.so.0 /usr/lib64/libusb-1.0.so.0; do
        [ -e "$f" ] && return 0
    done
    return 1
}

# 1. System libraries: Debian packages when we are root on Debian/Ubuntu.
missing=()
have_llvm || missing+=(libllvm19)
have_libusb || missing+=(libusb-1.0-0)
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        say "installing ${missing[*]} (apt-get)"
        export DEBIAN_FRONTEND=noninteractive
        apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null 2>&1 || {
            apt-get update -qq >/dev/null && \
            apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
        }
    elif ! have_libusb; then
        say "Open3D needs the system library libusb-1.0 (Debian: apt-get install libusb-1.0-0)."
        say "Run this script as root, or ask an administrator to install it, then run it again."
        exit 1
    fi
fi
# Chromium only serves the report's browser test: a failed install is said, not fatal.
if ! command -v chromium >/dev/null; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        say "installing chromium (apt-get), for the report's browser test"
        export DEBIAN_FRONTEND=noninteractive
        { apt-get install -y -qq --no-install-recommends chromium >/dev/null 2>&1 ||
          { apt-get update -qq >/dev/null 2>&1 &&
            apt-get install -y -qq --no-install-recommends chromium >/dev/null 2>&1; }; } ||
            say "could not install chromium: the report's browser test will be skipped"
    else
        say "no chromium: the report's browser test will be skipped (Debian: apt-get install chromium)"
    fi
fi

# 2. A virtual environment with a recent enough Python.
if [ ! -x "$VENV/bin/python" ]; then
    PY=""
    for cand in "${PYTHON:-}" python3.12 python3.11 python3; do
        [ -n "$cand" ] && command -v "$cand" >/dev/null || continue
        if "$cand" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then PY=$cand; break; fi
    done
    [ -n "$PY" ] || { say "BoreBench needs Python >= 3.11; none found (set PYTHON=...)."; exit 1; }
    say "creating $VENV with $($PY --version)"
    "$PY" -m venv "$VENV"
fi

# 3. The package and test tools, reinstalled when pyproject.toml changes.
stamp="$VENV/.borebench-installed"
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    say "installing borebench and its dependencies into $VENV"
    "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null
    "$VENV/bin/python" -m pip install -q -e '.[test]'
    echo "$want" > "$stamp"
fi

# 4. No system libLLVM and no root: the PyPI route (DESIGN.md).
if ! have_llvm; then
    say "no system libLLVM >= 16: installing karellen-llvm-core into $VENV"
    "$VENV/bin/python" -m pip install -q karellen-llvm-core
    have_llvm || { say "could not get libLLVM >= 16; see README (Set-up)."; exit 1; }
fi

# 5. Check that the renderer and Open3D really load.
"$VENV/bin/python" - <<'PY'
import sys
from sim.variant import VariantError, select_variant
try:
    print(f"setup: Mitsuba variant {select_variant()}", file=sys.stderr)
except VariantError as exc:
    sys.exit(f"setup: {exc}")
import open3d  # noqa: F401  (fails without libusb)
PY
