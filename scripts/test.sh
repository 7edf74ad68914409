#!/usr/bin/env bash
# The whole test suite: bootstraps MuJoCo and the rerun CLI (to verify .rrd files) if needed, checks formatting and lints, then runs every test
# of the workspace (unit, integration, doc-tests) in the one release profile.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh" --rerun
cd "$root"
cargo fmt --all -- --check
# Lints as errors (the workspace's [workspace.lints]: docs on public items, documented unsafe).
cargo clippy --workspace --all-targets -- -D warnings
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
cargo test --release --workspace "$@"
