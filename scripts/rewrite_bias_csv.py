#!/usr/bin/env python3
"""Rewrites committed bias.csv / bias-pairs.csv files to the current columns and meanings.

The column `true_value_sem` held two quantities under one name: the SEM over all M x R returns in
files written before 2026-12-15, the SEM over the M pairs (ddof 0) after. The current columns are
`true_value_sem_pairs`, `soft_true_value_sem_pairs` and `bias_sem_pairs`: over pairs, ddof 1. Each
is recomputed here from the run's own `bias-pairs.csv` (every pair's mean return and estimate), so
every committed row states the same quantity; rows written since 2026-12-15 are first checked to
give back their stored ddof-0 value. Columns a file lacks are written empty (Option fields) or NaN
(measurements it never made), as bc3 reads them.

`member_std` (the std of Q across the K critics at a pair; in bias.csv its mean over pairs) is the
sample std, ddof 1, since 2026-12-24: a run's summary.json says so with "member_std_ddof": 1.
Files of a run whose summary.json lacks that key hold the ddof-0 std (population over the K
critics) and are rescaled by sqrt(K / (K - 1)) (NaN for one critic), after which its summary.json
gets the key, so a second pass changes nothing. Usage: scripts/rewrite_bias_csv.py results/
"""
import json
import csv
import math
import pathlib
import sys

BIAS = ("step,pairs,rollouts,alpha,updates,members,estimate,true_value,bias,soft_true_value,soft_bias,"
        "normalized_bias_mean,normalized_bias_std,plain_normalized_bias_mean,plain_normalized_bias_std,"
        "true_value_sem_pairs,soft_true_value_sem_pairs,mean_estimate,mean_bias,mean_soft_bias,"
        "mean_normalized_bias_mean,member_std,bias_sem_pairs,env_steps,seconds").split(",")
PAIRS = "step,index,estimate,mean_estimate,member_std,true_mean,true_std,soft_mean,soft_std".split(",")
EMPTY_IF_MISSING = {"updates", "members"}


def sem(values, ddof):
    n = len(values)
    if n < 2:
        return math.nan
    m = sum(values) / n
    return math.sqrt(sum((v - m) ** 2 for v in values) / (n - ddof) / n)


def fmt(x):
    return "NaN" if math.isnan(x) else repr(x)


def write(path, header, rows):
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for r in rows:
            w.writerow([r.get(c, "") for c in header])
    tmp.replace(path)


def members_of(bias_path, rows):
    """K, from the rows' `members` column, else the run's config."""
    ks = {r.get("members", "") for r in rows} - {""}
    if ks:
        (k,) = ks
        return int(k)
    config = bias_path.with_name("config.toml").read_text()
    for line in config.splitlines():
        key, _, value = line.partition("=")
        if key.strip() == "members":
            return int(value.strip())
    raise ValueError(f"{bias_path}: no member count in its rows or config.toml")


def to_ddof1(value, k):
    """A ddof-0 std over k values as the ddof-1 one."""
    x = float(value)
    return "NaN" if k < 2 or math.isnan(x) else fmt(x * math.sqrt(k / (k - 1)))


def rewrite(bias_path):
    pairs_path = bias_path.with_name("bias-pairs.csv")
    summary_path = bias_path.with_name("summary.json")
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else None
    pairs = list(csv.DictReader(pairs_path.open()))
    by_step = {}
    for p in pairs:
        by_step.setdefault(p["step"], []).append(p)
    rows = list(csv.DictReader(bias_path.open()))
    for r in rows:
        ps = by_step[r["step"]]
        assert len(ps) == int(r["pairs"]), f"{bias_path}: step {r['step']} has {len(ps)} pairs, not {r['pairs']}"
        true = [float(p["true_mean"]) for p in ps]
        soft = [float(p["soft_mean"]) for p in ps]
        bias = [float(p["estimate"]) - float(p["true_mean"]) for p in ps]
        if "bias_sem" in r:  # written since 2026-12-15: the stored ddof-0 values come back
            for old, values in [("true_value_sem", true), ("soft_true_value_sem", soft), ("bias_sem", bias)]:
                assert math.isclose(float(r[old]), sem(values, 0), rel_tol=1e-9), (bias_path, r["step"], old)
        for col in BIAS:
            if col not in r:
                r[col] = "" if col in EMPTY_IF_MISSING else "NaN"
        r["true_value_sem_pairs"] = fmt(sem(true, 1))
        r["soft_true_value_sem_pairs"] = fmt(sem(soft, 1))
        r["bias_sem_pairs"] = fmt(sem(bias, 1))
    ddof0 = summary is not None and summary.get("member_std_ddof") != 1
    if ddof0:
        k = members_of(bias_path, rows)
        for r in rows:
            r["member_std"] = to_ddof1(r["member_std"], k)
        for p in pairs:
            p["member_std"] = to_ddof1(p["member_std"], k)
    write(bias_path, BIAS, rows)
    for p in pairs:
        for col in PAIRS:
            p.setdefault(col, "NaN")
    write(pairs_path, PAIRS, pairs)
    if ddof0:
        summary["member_std_ddof"] = 1
        tmp = summary_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(summary, indent=2) + "\n")
        tmp.replace(summary_path)
    return len(rows)


if __name__ == "__main__":
    root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results")
    for path in sorted(root.rglob("bias.csv")):
        print(f"{path}: {rewrite(path)} rows")
