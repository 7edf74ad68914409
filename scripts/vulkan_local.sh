#!/usr/bin/env bash
# A Vulkan driver for the GPU-backend tests on any machine: a GPU's own driver if one is
# installed, else Mesa's software rasteriser lavapipe (Debian `mesa-vulkan-drivers`), which
# runs burn's wgpu backend on the CPU. Installs it when missing (root with apt-get only).
#
#   scripts/vulkan_local.sh     exit 0: a Vulkan ICD is present (now); exit 3: none, and why
set -euo pipefail
say() { echo "vulkan_local: $*" >&2; }

have_icd() {
  for d in /usr/share/vulkan/icd.d /etc/vulkan/icd.d /usr/local/share/vulkan/icd.d; do
    ls "$d"/*.json >/dev/null 2>&1 && return 0
  done
  return 1
}

if have_icd && ldconfig -p 2>/dev/null | grep -q 'libvulkan\.so\.1'; then
  exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
  say "no Vulkan driver, and it cannot be installed here (needs root and apt-get): install mesa-vulkan-drivers"
  exit 3
fi
say "installing Mesa's software Vulkan driver (Debian packages mesa-vulkan-drivers, libvulkan1)"
{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
    mesa-vulkan-drivers libvulkan1; } >&2 \
  || { say "apt-get install mesa-vulkan-drivers libvulkan1 failed"; exit 3; }
have_icd || { say "mesa-vulkan-drivers installed but no Vulkan ICD file found"; exit 3; }
