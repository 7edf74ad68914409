#!/usr/bin/env bash
# A newcomer's path, end to end and timed: clone this checkout into a temporary directory, give
# it an empty CARGO_TARGET_DIR, then run the README's two commands as a new user would:
# `scripts/run.sh` (build, train BC3 on Hopper for a quick look, plot) and `scripts/test.sh`.
# Prints one summary line against the targets (first training step <= 15 min, figure <= 18 min,
# test suite <= 25 min after it) and the load average before and after. Not part of the test
# command: it builds everything from nothing (~40 min on 2 cores). Run it on a quiet machine:
#   scripts/fresh_clone_check.sh            # keeps the clone for a look: its path is printed
#   BC3_FRESH_KEEP=0 scripts/fresh_clone_check.sh   # removes it at the end
#   BC3_FRESH_TARGET=/empty/dir scripts/fresh_clone_check.sh   # builds there
set -euo pipefail
src="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
work="$(mktemp -d "${TMPDIR:-/tmp}/bc3-fresh.XXXXXX")"
log="$work/fresh_clone_check.log"
git clone -q "$src" "$work/bc3"
# BC3_FRESH_TARGET: an empty folder to build in instead of one inside $work (e.g. CI's cache
# folder, emptied, so that the check leaves it warm).
export CARGO_TARGET_DIR="${BC3_FRESH_TARGET:-$work/target}"
if [ -n "$(ls -A "$CARGO_TARGET_DIR" 2>/dev/null)" ]; then
  echo "fresh_clone_check: $CARGO_TARGET_DIR is not empty: give BC3_FRESH_TARGET an empty folder" >&2
  exit 2
fi
unset BC3_README_STEPS BC3_DEPS_DIR # from nothing: no shared downloads either
load() { cut -d' ' -f1-3 /proc/loadavg; }
before="$(load)"
echo "fresh_clone_check: clone in $work/bc3, empty target dir $CARGO_TARGET_DIR, load before: $before" | tee "$log"
cd "$work/bc3"
t0=$(date +%s)
# The first training step: the run directory's config.toml appears when training starts.
marker="runs/readme/bc3-Hopper-v5-s0/config.toml"
( while [ ! -f "$marker" ]; do sleep 2; done; echo $(( $(date +%s) - t0 )) > "$work/first_step" ) &
watcher=$!
scripts/run.sh >> "$log" 2>&1 || { kill "$watcher" 2>/dev/null; echo "fresh_clone_check: scripts/run.sh failed, see $log" >&2; exit 1; }
t_figure=$(( $(date +%s) - t0 ))
wait "$watcher" 2>/dev/null || true
t_first="$(cat "$work/first_step" 2>/dev/null || echo '?')"
[ -f runs/readme/figure.png ] || { echo "fresh_clone_check: no runs/readme/figure.png, see $log" >&2; exit 1; }
t1=$(date +%s)
scripts/test.sh >> "$log" 2>&1 || { echo "fresh_clone_check: scripts/test.sh failed, see $log" >&2; exit 1; }
t_test=$(( $(date +%s) - t1 ))
after="$(load)"
mmss() { printf '%dm%02ds' $(( $1 / 60 )) $(( $1 % 60 )); }
verdict() { if [ "$1" != '?' ] && [ "$1" -le "$2" ]; then echo ok; else echo OVER; fi; }
echo "fresh_clone_check: first training step $(mmss "${t_first/\?/0}") ($(verdict "$t_first" 900), target 15m), figure $(mmss "$t_figure") ($(verdict "$t_figure" 1080), target 18m), then test.sh $(mmss "$t_test") ($(verdict "$t_test" 1500), target 25m); load before $before, after $after; log $log" | tee -a "$log"
if [ "${BC3_FRESH_KEEP:-1}" = 0 ]; then rm -rf "$work"; fi
