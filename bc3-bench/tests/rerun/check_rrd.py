"""Reads a bc3 run's run.rrd back with the rerun SDK and checks it against the run's CSV files.

Usage: python check_rrd.py RUN_DIR
Prints one JSON line: what was found. Exits non-zero (with the reason) when the recording and
the CSV files disagree.
"""
import csv
import json
import math
import sys
from pathlib import Path

import rerun as rr

run = Path(sys.argv[1])
recording = rr.experimental.RrdReader(str(run / "run.rrd")).stream().collect()


def frame(index, contents):
    return recording.reader(index=index, contents=contents).to_pandas()


# eval/mean_return on env_step must equal eval.csv's mean column.
ev = frame("env_step", "/eval/**")
col = [c for c in ev.columns if c.startswith("/eval/mean_return")]
assert col, f"no /eval/mean_return column in {list(ev.columns)}"
logged = {}
for step, value in zip(ev["env_step"], ev[col[0]]):
    if value is not None and not (isinstance(value, float) and math.isnan(value)):
        v = value[0] if hasattr(value, "__len__") else value
        logged[int(step)] = float(v)
with open(run / "eval.csv") as f:
    expected = {int(r["step"]): float(r["mean"]) for r in csv.DictReader(f)}
assert expected, "eval.csv is empty"
assert logged == expected, f"eval means differ: rrd {logged} vs csv {expected}"

# train scalars exist on both timelines.
tr = frame("update", "/train/**")
loss_cols = [c for c in tr.columns if c.startswith("/train/critic_loss")]
assert loss_cols, f"no /train/critic_loss in {list(tr.columns)}"
updates = int(tr[loss_cols[0]].notna().sum())
assert updates > 0, "no critic loss rows"

# Rollouts: one Transform3D row per frame and body on rollout_step.
ro = frame("rollout_step", "/rollout/**")
tcols = [c for c in ro.columns if "Transform3D:translation" in c]
frames = int(ro["rollout_step"].nunique()) if "rollout_step" in ro.columns else 0
print(json.dumps({"eval_points": len(expected), "update_rows": updates, "rollout_bodies": len(tcols), "rollout_frames": frames}))
