#!/usr/bin/env bash
# Installs Mesa's software Vulkan driver (lavapipe) when no Vulkan driver is present.
# Debian/Ubuntu only; needs root (or sudo). Does nothing when a Vulkan ICD is already installed.
set -euo pipefail
have_icd() {
    local icds loader
    icds=$(ls /usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json 2>/dev/null || true)
    loader=$(ldconfig -p 2>/dev/null || true)
    [ -n "$icds" ] && [[ "$loader" == *libvulkan.so.1* ]]
}
if have_icd; then
    echo "install-lavapipe: a Vulkan driver is already installed"
    exit 0
fi
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers libvulkan1 >/dev/null
have_icd || { echo "install-lavapipe: Vulkan driver still missing after install" >&2; exit 1; }
echo "install-lavapipe: installed mesa-vulkan-drivers libvulkan1"
