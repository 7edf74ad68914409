#!/usr/bin/env bash
# The test suite: bootstraps MuJoCo and the rerun CLI (to verify .rrd files) if needed, checks
# formatting and lints, then runs every test of the workspace (unit, integration, doc-tests) in
# the one release profile, and the Python package's tests:
#   1. the CPU build (flex + ndarray: what `scripts/run.sh` and `cargo bc3` build), every test;
#   2. the Python package: scripts/test_python.sh (a fresh venv, `pip install ./bc3-py[test]`,
#      pytest on bc3-py/tests), then scripts/test_wheel.sh (the manylinux wheel of
#      scripts/build_wheel.sh, installed and trained with in a venv without Rust on PATH).
#   scripts/test.sh --gpu adds (what .ci/run runs, so every landing tests the wgpu path):
#   3. the GPU variant (`--no-default-features --features bc3-core/wgpu`: wgpu and flex, without
#      the NdArray backend, which its tests do not use and which would cost ~3 min to compile a
#      second time), only the two GPU test binaries (`gpu`, `gpu_train`), on whatever Vulkan
#      driver there is (bootstrapping Mesa's software one, lavapipe, where no GPU is). The two
#      binaries run side by side. Cargo keeps both builds, so later runs rebuild neither. It is
#      most of a run from nothing: a second build of burn's GPU stack, and lavapipe's kernel
#      compiles.
# Extra arguments go to the CPU run's `cargo test` (e.g. `scripts/test.sh resume::`); the Python
# stage (and, with --gpu, the GPU stage) then runs only with BC3_GPU_TESTS=1.
set -euo pipefail
gpu=0
if [ "${1:-}" = "--gpu" ]; then
  gpu=1
  shift
fi
stages=2
if [ "$gpu" = 1 ]; then stages=3; fi
# Each stage's start, in seconds since this script began (the test command's time, by stage).
stage() { echo "test.sh: [${SECONDS}s] stage $1 of $stages, $2" >&2; }
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh" --rerun
cd "$root"
cargo fmt --all -- --check
# Lints as errors (the workspace's [workspace.lints]: docs on public items, documented unsafe),
# on the CPU build's sources (code behind the GPU features is type-checked by --gpu's stage 3).
# In the release profile, so that the proc macros and build scripts run.sh's build compiled serve
# the lints too (in the dev profile clippy compiles every one of them again); no code of the
# workspace depends on debug assertions, so both profiles lint the same code.
cargo clippy --release --workspace --all-targets -- -D warnings
# The .rrd read-back test must not skip here (it may when a bare `cargo test` lacks the venv).
export BC3_REQUIRE_RERUN=1
export BC3_REQUIRE_MKL=1 # the bootstrap installs MKL; its tests must not skip in CI
# On exit, however it comes: stop the local SLURM and the GPU stage's background test binary.
stop_slurm=0
train_pid=""
cleanup() {
  if [ -n "$train_pid" ]; then kill "$train_pid" 2>/dev/null || true; fi
  if [ "$stop_slurm" = 1 ]; then "$root/scripts/slurm_local.sh" stop; fi
}
trap cleanup EXIT
# A real single-node SLURM for the `sweep --slurm` test (installs slurm-wlm and munge when root).
if slurm_env="$("$root/scripts/slurm_local.sh" start)"; then
  eval "$slurm_env"
  export BC3_REQUIRE_SLURM=1
  stop_slurm=1
else
  echo "test.sh: no local SLURM (see the message above); the SLURM test will skip" >&2
fi
stage 1 "the CPU build"
# Without bc3-py, which has no Rust tests: maturin builds it in the Python stage with its own
# pyo3 configuration (PYO3_CONFIG_FILE), and building it here too would rebuild pyo3 in each.
cargo test --release --workspace --exclude bc3-py "$@"
if [ "$#" -gt 0 ] && [ "${BC3_GPU_TESTS:-0}" != 1 ]; then
  echo "test.sh: filtered run: the Python (and GPU) stages skipped (BC3_GPU_TESTS=1 runs them)" >&2
  exit 0
fi
stage 2 "the Python package (pip install ./bc3-py in a fresh venv, pytest; the manylinux wheel without Rust)"
"$root/scripts/test_python.sh"
"$root/scripts/test_wheel.sh"
if [ "$gpu" != 1 ]; then
  echo "test.sh: [${SECONDS}s] done (the GPU variant's tests: scripts/test.sh --gpu)" >&2
  exit 0
fi
# Mesa's Vulkan loader wants a runtime directory (else it prints an error per device it opens).
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/bc3-xdg-$(id -u)}"
mkdir -p -m 700 "$XDG_RUNTIME_DIR"
if "$root/scripts/vulkan_local.sh"; then
  export BC3_REQUIRE_WGPU=1 # the GPU tests must not skip
else
  echo "test.sh: no Vulkan driver (see the message above); the GPU tests will skip" >&2
  export BC3_NO_VULKAN=1
fi
stage 3 "the GPU variant (--no-default-features --features bc3-core/wgpu): the GPU tests"
gpu_tests=(cargo test --release --workspace --no-default-features --features bc3-core/wgpu)
"${gpu_tests[@]}" --test gpu --test gpu_train --no-run
# The two GPU test binaries run side by side. lavapipe compiles each new kernel with LLVM on the
# thread that first launches it, and `gpu_train` is one training process, so alone it leaves the
# second core partly idle. On the 2-core Zen 4 this stage took 601 s one after the other and
# 493 s side by side from an empty Mesa shader cache, 339 s and 302-318 s with it warm
# (docs/bench/ci-gpu-stage-2026-12-20.md).
train_log="$(mktemp)"
"${gpu_tests[@]}" --test gpu_train >"$train_log" 2>&1 &
train_pid=$!
gpu_status=0
"${gpu_tests[@]}" --test gpu || gpu_status=$?
train_status=0
wait "$train_pid" || train_status=$?
train_pid=""
echo "test.sh: the gpu_train binary's output (it ran beside the gpu binary):" >&2
cat "$train_log"
rm -f "$train_log"
if [ "$gpu_status" != 0 ] || [ "$train_status" != 0 ]; then
  echo "test.sh: the GPU tests failed (gpu: exit $gpu_status, gpu_train: exit $train_status)" >&2
  exit 1
fi
echo "test.sh: [${SECONDS}s] done" >&2
