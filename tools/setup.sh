#!/usr/bin/env bash
# Build and test prerequisites on a fresh Debian/Ubuntu machine (root or sudo):
# cmake and nasm build the vendored libjpeg-turbo (the `turbojpeg` crate, with SIMD), then
# tools/install-lavapipe.sh adds a software Vulkan driver where no Vulkan driver exists.
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
missing=()
for tool in cmake nasm; do
    command -v "$tool" >/dev/null 2>&1 || missing+=("$tool")
done
if [ ${#missing[@]} -gt 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    echo "setup: installed ${missing[*]}"
else
    echo "setup: cmake and nasm are already installed"
fi
tools/install-lavapipe.sh
