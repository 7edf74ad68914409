#!/usr/bin/env bash
# Long experiments that outlive a sitting: a sweep runs in the background, `nice`d, in a run
# directory OUTSIDE the checkout (BC3_RUNS, default ~/bc3-runs), from a copy of the release
# binary (so a rebuild of the checkout cannot pull it from under the running cells). A later
# sitting on the same machine finds the runs there and `start` resumes the sweep: finished
# cells are skipped, cut-off ones continue from their last checkpoint.
#   scripts/experiments.sh start SWEEP_TOML [JOBS]  start or resume (JOBS default 2)
#   scripts/experiments.sh pause                    kill -STOP every running sweep and its cells
#   scripts/experiments.sh resume                   kill -CONT them
#   scripts/experiments.sh status                   what runs, and each cell's state
# Pause them during any timing (benchmarks, build times): their cores are then quiet, and
# nothing is lost (never kill them to make room).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
runs="${BC3_RUNS:-$HOME/bc3-runs}"
mkdir -p "$runs/bin" "$runs/logs"
die() { printf 'experiments: error: %s\n' "$*" >&2; exit 1; }

# Process groups of the sweeps this script started and that still run.
groups() {
  for f in "$runs"/logs/*.pgid; do
    [ -f "$f" ] || continue
    local g; g="$(cat "$f")"
    if kill -0 -- "-$g" 2>/dev/null; then echo "$g"; else rm -f "$f"; fi
  done
}

case "${1:-}" in
  start)
    sweep="${2:?usage: scripts/experiments.sh start SWEEP_TOML [JOBS]}"
    jobs="${3:-2}"
    [ -f "$sweep" ] || die "no sweep file $sweep"
    name="$(basename "$sweep" .toml)"
    if [ -f "$runs/logs/$name.pgid" ] && kill -0 -- "-$(cat "$runs/logs/$name.pgid")" 2>/dev/null; then
      die "sweep $name already runs (process group $(cat "$runs/logs/$name.pgid")); 'status' shows it"
    fi
    "$root/scripts/bootstrap.sh"
    (cd "$root" && cargo build --release --quiet --bin bc3-bench)
    target="${CARGO_TARGET_DIR:-$root/target}"
    rev="$(git -C "$root" rev-parse --short HEAD)$(git -C "$root" diff --quiet || echo -dirty)"
    bin="$runs/bin/bc3-bench-$rev"
    cp "$target/release/bc3-bench" "$bin.tmp" && mv "$bin.tmp" "$bin"
    cd "$root"
    setsid nohup nice -n 10 "$bin" sweep "$sweep" --out "$runs" --jobs "$jobs" \
      >> "$runs/logs/$name.log" 2>&1 < /dev/null &
    echo $! > "$runs/logs/$name.pgid"
    # setsid gives the sweep its own session, and with the kernel's autogroup scheduling a
    # process's nice value only ranks it within its session: lower the whole group's weight, or
    # the "niced" cells still take half the cores from a build beside them.
    if [ -w "/proc/$!/autogroup" ]; then echo 10 > "/proc/$!/autogroup" 2>/dev/null || true; fi
    echo "experiments: $name started (process group $!, binary $bin), runs in $runs/$name, log $runs/logs/$name.log"
    ;;
  pause)
    for g in $(groups); do kill -STOP -- "-$g" && echo "experiments: paused process group $g"; done ;;
  resume)
    for g in $(groups); do kill -CONT -- "-$g" && echo "experiments: resumed process group $g"; done ;;
  status)
    for f in "$runs"/logs/*.pgid; do
      [ -f "$f" ] || continue
      g="$(cat "$f")"
      if kill -0 -- "-$g" 2>/dev/null; then
        state="$(ps -o stat= -p "$g" 2>/dev/null | head -c1)"
        echo "$(basename "$f" .pgid): process group $g $([ "$state" = T ] && echo paused || echo running)"
      fi
    done
    for d in "$runs"/*/; do
      [ -d "$d" ] && [ "$(basename "$d")" != bin ] && [ "$(basename "$d")" != logs ] || continue
      for c in "$d"*/; do
        [ -f "$c/config.toml" ] || continue
        if [ -f "$c/summary.json" ]; then s=done
        elif [ -f "$c/checkpoints/last.bc3" ]; then s="checkpointed, $(tail -n1 "$c/eval.csv" 2>/dev/null | cut -d, -f1) steps evaluated"
        else s=started; fi
        echo "  $(basename "$d")/$(basename "$c"): $s"
      done
    done
    ;;
  *) sed -n '2,13p' "$0"; exit 2 ;;
esac
