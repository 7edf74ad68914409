#!/usr/bin/env bash
# Copies the small files of every FINISHED run (one with summary.json) of the given sweeps from
# runs/<sweep>/ into results/<sweep>/ (config.toml, eval.csv, episodes.csv, bias.csv,
# bias-pairs.csv, summary.json; never checkpoints, metrics.csv or .rrd recordings), brings
# their bias files to the current columns (scripts/rewrite_bias_csv.py), then regenerates
# docs/results.md and its figures from everything under results/.
#
#   scripts/collect_results.sh fig1-walker2d fig3-hopper controlled-table1-hopper
#   BC3_BIN=target/release/bc3-bench scripts/collect_results.sh ...   (no cargo step)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
runs="${BC3_RUNS:-runs}"
[ "$#" -ge 1 ] || { echo "usage: $0 SWEEP_NAME... (directories under $runs/)" >&2; exit 2; }
for sweep in "$@"; do
  [ -d "$runs/$sweep" ] || { echo "no $runs/$sweep: run the sweep first (configs/sweeps/results/$sweep.toml)" >&2; exit 2; }
  for dir in "$runs/$sweep"/*/; do
    run="$(basename "$dir")"
    [ -f "$dir/summary.json" ] || { [ "$run" = logs ] || echo "skip $sweep/$run (not finished)"; continue; }
    dest="results/$sweep/$run"
    mkdir -p "$dest"
    for f in config.toml eval.csv episodes.csv bias.csv bias-pairs.csv summary.json; do
      [ -f "$dir/$f" ] && cp "$dir/$f" "$dest/$f.tmp" && mv "$dest/$f.tmp" "$dest/$f"
    done
    echo "collected $dest"
  done
  # Cells run by a binary older than the current bias columns (a sweep keeps its pinned binary)
  # are brought to them from their own bias-pairs.csv (idempotent).
  python3 scripts/rewrite_bias_csv.py "results/$sweep" >/dev/null
done
# BC3_BIN=path/to/bc3-bench skips the build step (a release binary of this checkout).
if [ -n "${BC3_BIN:-}" ]; then
  "$BC3_BIN" report results --out docs/results.md
else
  scripts/run.sh report results --out docs/results.md
fi
