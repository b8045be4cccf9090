#!/usr/bin/env bash
# Build and test prerequisites on a fresh Debian/Ubuntu machine (root or sudo):
# cmake and nasm build the vendored libjpeg-turbo (the `turbojpeg` crate, with SIMD), then
# tools/install-lavapipe.sh adds a software Vulkan driver where no Vulkan driver exists.
# `tools/setup.sh --python` also makes .venv, the Python package's build and test environment
# (crates/python/requirements-dev.txt: maturin, numpy, pytest, ray, ...): a virtual environment
# because Debian's own pip refuses system-wide installs (PEP 668).
set -euo pipefail
cd "$(dirname "$0")/.."
python=false
for arg in "$@"; do
    case "$arg" in
        --python) python=true ;;
        *) echo "setup: unknown argument \`$arg\` (expected --python)" >&2; exit 2 ;;
    esac
done
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
missing=()
for tool in cmake nasm; do
    command -v "$tool" >/dev/null 2>&1 || missing+=("$tool")
done
# python3 -m venv needs Debian's python3-venv (ensurepip) besides python3 itself.
if $python && ! { command -v python3 >/dev/null 2>&1 && python3 -c 'import ensurepip, venv' 2>/dev/null; }; then
    missing+=(python3 python3-venv)
fi
if [ ${#missing[@]} -gt 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    echo "setup: installed ${missing[*]}"
else
    echo "setup: cmake and nasm are already installed"
fi
tools/install-lavapipe.sh
if $python; then
    [ -x .venv/bin/python ] || python3 -m venv .venv
    .venv/bin/python -m pip install -q --disable-pip-version-check -r crates/python/requirements-dev.txt
    echo "setup: .venv has crates/python/requirements-dev.txt"
fi
