#!/usr/bin/env bash
# The main job: bootstraps MuJoCo if needed, then runs bc3-bench (release build).
#   scripts/run.sh                  BC3 (paper preset) on Hopper-v5 for a quick look (15k env
#                                   steps, ~2.5 min on 2 cores), then its plot: results in runs/readme/
#   scripts/run.sh <subcommand> ... any bc3-bench command, e.g. `train CONFIG`, `plot`, `bench env`
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh"
cd "$root"
# The test suite's CPU build (no -p, flex + ndarray, no GPU code: burn compiles once for both
# commands). A GPU build is a feature away: `--features bc3-core/wgpu` (see the README).
build=(--release --quiet --bin bc3-bench)
if [ "$#" -gt 0 ]; then exec cargo run "${build[@]}" -- "$@"; fi
cargo build "${build[@]}"
bin="${CARGO_TARGET_DIR:-$root/target}/release/bc3-bench"
run_dir=runs/readme/bc3-Hopper-v5-s0
steps="${BC3_README_STEPS:-15000}"
if [ -f "$run_dir/checkpoints/last.bc3" ]; then
  "$bin" train --resume "$run_dir" --steps "$steps"   # finishes a killed run; no-op when done
else
  # One recorded rollout every 5000 steps, so that the .rrd shows the hopper moving.
  "$bin" train configs/paper/bc3-hopper.toml --steps "$steps" --name readme --force --set trainer.video_every=5000
fi
"$bin" plot runs/readme --out runs/readme/figure --title "BC3 on Hopper-v5 (paper preset, ${steps} steps)"
echo "results: $run_dir/ (config.toml, eval.csv, metrics.csv, run.rrd, ...), runs/readme/figure.{png,svg,md}"
