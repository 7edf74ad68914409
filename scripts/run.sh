#!/usr/bin/env bash
# The main job: bootstraps MuJoCo if needed, then runs bc3-bench (release build).
#   scripts/run.sh                  the default job (a Hopper-v5 demo)
#   scripts/run.sh <subcommand> ... any bc3-bench command, e.g. `bench env` or `replay ...`
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh"
cd "$root"
if [ "$#" -eq 0 ]; then set -- demo --env Hopper-v5 --episodes 5; fi
exec cargo run --release --quiet -p bc3-bench -- "$@"
