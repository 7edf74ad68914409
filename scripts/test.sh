#!/usr/bin/env bash
# The whole test suite: bootstraps MuJoCo, the rerun CLI (to verify .rrd files) and a Vulkan driver if needed, checks formatting and lints, then runs every test
# of the workspace (unit, integration, doc-tests) in the one release profile.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh" --rerun
cd "$root"
cargo fmt --all -- --check
# The suite builds the wgpu backend too (one build: burn compiles once, with it) and runs the
# GPU tests on whatever Vulkan driver there is: lavapipe, Mesa's software one, where no GPU is.
features=(--features bc3-core/wgpu)
# Mesa's Vulkan loader wants a runtime directory (else it prints an error per device it opens).
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/bc3-xdg-$(id -u)}"
mkdir -p -m 700 "$XDG_RUNTIME_DIR"
if "$root/scripts/vulkan_local.sh"; then
  export BC3_REQUIRE_WGPU=1 # the GPU tests must not skip
else
  echo "test.sh: no Vulkan driver (see the message above); the GPU tests will skip" >&2
  export BC3_NO_VULKAN=1
fi
# Lints as errors (the workspace's [workspace.lints]: docs on public items, documented unsafe).
cargo clippy --workspace --all-targets "${features[@]}" -- -D warnings
# The .rrd read-back test must not skip here (it may when a bare `cargo test` lacks the venv).
export BC3_REQUIRE_RERUN=1
export BC3_REQUIRE_MKL=1 # the bootstrap installs MKL; its tests must not skip in CI
# A real single-node SLURM for the `sweep --slurm` test (installs slurm-wlm and munge when root).
if slurm_env="$("$root/scripts/slurm_local.sh" start)"; then
  eval "$slurm_env"
  export BC3_REQUIRE_SLURM=1
  trap '"$root/scripts/slurm_local.sh" stop' EXIT
else
  echo "test.sh: no local SLURM (see the message above); the SLURM test will skip" >&2
fi
cargo test --release --workspace "${features[@]}" "$@"
