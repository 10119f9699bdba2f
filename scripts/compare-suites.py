#!/usr/bin/env python3
"""Compares MAGEC in two runs of the same experiment suite (two policies).

    scripts/compare-suites.py paper OLD/runs.csv NEW/runs.csv [OLD_NAME NEW_NAME]
    scripts/compare-suites.py generalisation OLD/runs.csv NEW/runs.csv [OLD_NAME NEW_NAME]
    scripts/compare-suites.py ratios RUNS.csv

paper: MAGEC's time-averaged idleness and idleness at the end (mean over
seeds) per setting, old and new. generalisation: per setting, MAGEC's
time-averaged idleness over the best classic strategy's in that setting
(mean over seeds of each), old and new, and a summary (median, worst, how
many settings at or below 1.00 / 1.02 / 1.05). ratios: one run of the
generalisation suite, MAGEC against the best classic strategy per setting,
summed up overall, per map, per fleet size, per delivery rate and with or
without attrition (the suite's targets: at most 1.02 in 90 % of the
settings, never above 1.15). OLD_NAME and NEW_NAME (default "old" and
"new") head the columns, e.g. "int8 f32" for the same policy at two
precisions. Markdown on stdout.
"""
import collections
import csv
import statistics
import sys


def setting(r):
    return (r["map"], int(r["agents"]), r["obs_radius_m"], r["comms"], r["attrition_s"] or "none")


def runs(path):
    by = collections.defaultdict(list)
    for r in csv.DictReader(open(path)):
        by[(setting(r), r["strategy"])].append(r)
    return by


def mean(rows, col):
    return statistics.mean(float(r[col]) for r in rows)


def paper(old, new, names=("old", "new")):
    o, n = names
    print(f"| map | robots | radius (m) | delivered | attrition (s) | n | {o} time-averaged (s) | {n} time-averaged (s) | {n} / {o} | {o} at the end (s) | {n} at the end (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for (k, s) in sorted(old):
        if s != "magec" or (k, s) not in new:
            continue
        a, b = old[(k, s)], new[(k, s)]
        print(f"| {k[0]} | {k[1]} | {k[2]} | {float(k[3]):.0%} | {k[4]} | {len(a)} | "
              f"{mean(a, 'avg_idleness_s'):.1f} | {mean(b, 'avg_idleness_s'):.1f} | "
              f"{mean(b, 'avg_idleness_s') / mean(a, 'avg_idleness_s'):.3f} | "
              f"{mean(a, 'tail_idleness_s'):.1f} | {mean(b, 'tail_idleness_s'):.1f} |")


def ratios(by):
    out = {}
    for (k, s), rows in by.items():
        if s != "magec":
            continue
        classic = [(mean(v, "avg_idleness_s"), st) for (kk, st), v in by.items() if kk == k and st != "magec"]
        if classic:
            best, who = min(classic)
            out[k] = (mean(rows, "avg_idleness_s") / best, who, len(rows))
    return out


def generalisation(old, new, names=("old", "new")):
    a, b = ratios(old), ratios(new)
    keys = sorted(set(a) & set(b))
    print(f"| map | robots | radius (m) | delivered | attrition (s) | n | best classic | {names[0]} ratio | {names[1]} ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for k in keys:
        print(f"| {k[0]} | {k[1]} | {k[2]} | {float(k[3]):.0%} | {k[4]} | {a[k][2]} | {a[k][1]} | {a[k][0]:.3f} | {b[k][0]:.3f} |")
    print()
    print("| policy | settings | median ratio | worst ratio | ≤ 1.00 | ≤ 1.02 | ≤ 1.05 |")
    print("|---|---|---|---|---|---|---|")
    for name, d in zip(names, (a, b)):
        v = [d[k][0] for k in keys]
        print(f"| {name} | {len(v)} | {statistics.median(v):.3f} | {max(v):.3f} | "
              f"{sum(x <= 1.0 for x in v)} | {sum(x <= 1.02 for x in v)} | {sum(x <= 1.05 for x in v)} |")


def summary_row(name, v):
    return (f"| {name} | {len(v)} | {statistics.median(v):.3f} | {max(v):.3f} | "
            f"{sum(x <= 1.0 for x in v)} | {sum(x <= 1.02 for x in v)} ({sum(x <= 1.02 for x in v) / len(v):.0%}) | "
            f"{sum(x <= 1.15 for x in v)} |")


def single(by):
    r = ratios(by)
    keys = sorted(r)
    print("## MAGEC over the best classic strategy, per setting")
    print()
    print("Time-averaged idleness, mean over seeds, MAGEC's divided by the best classic strategy's in the same setting.")
    print()
    print("| map | robots | radius (m) | delivered | attrition (s) | n | best classic | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for k in keys:
        print(f"| {k[0]} | {k[1]} | {k[2]} | {float(k[3]):.0%} | {k[4]} | {r[k][2]} | {r[k][1]} | {r[k][0]:.3f} |")
    print()
    print("## Summary")
    print()
    print("| settings | n | median ratio | worst ratio | ≤ 1.00 | ≤ 1.02 | ≤ 1.15 |")
    print("|---|---|---|---|---|---|---|")
    print(summary_row("all", [r[k][0] for k in keys]))
    for label, part in (("map", lambda k: k[0]), ("robots", lambda k: k[1]),
                        ("delivered", lambda k: f"{float(k[3]):.0%}"),
                        ("attrition", lambda k: "none" if k[4] == "none" else "a robot lost")):
        groups = collections.defaultdict(list)
        for k in keys:
            groups[part(k)].append(r[k][0])
        for g in sorted(groups):
            print(summary_row(f"{label} {g}", groups[g]))


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "ratios":
        single(runs(sys.argv[2]))
        sys.exit(0)
    if len(sys.argv) not in (4, 6) or sys.argv[1] not in ("paper", "generalisation"):
        sys.exit(__doc__)
    old, new = runs(sys.argv[2]), runs(sys.argv[3])
    names = tuple(sys.argv[4:6]) or ("old", "new")
    (paper if sys.argv[1] == "paper" else generalisation)(old, new, names)
