#!/usr/bin/env bash
# The whole test suite: bootstraps MuJoCo if needed, checks formatting, then runs every test
# of the workspace (unit, integration, doc-tests) in the one release profile.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh"
cd "$root"
cargo fmt --all -- --check
cargo test --release --workspace "$@"
