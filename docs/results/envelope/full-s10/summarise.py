"""Issue 11 Sect. 5 from the campaigns' runs.csv: per scenario and controller, success
(total, inside E_p = P_ie, outside = P_nie), the plant-judged failures by reason, envelope
violation samples per limit, t_p, and the nominal flight.

    python docs/results/envelope/full-s10/summarise.py DIR [DIR ...] > tables.md
"""
import collections
import csv
import sys
from pathlib import Path

ORDER = ["st-mpc", "mpc", "zoro", "st-mpc-lqr"]


def pct(ok, n):
    return f"{100 * ok / n:.1f}" if n else "n/a"


def violations(runs):
    per_limit = collections.Counter()
    for r in runs:
        for item in filter(None, (r["envelope_violations"] or "").split(";")):
            limit, _, count = item.partition(":")
            per_limit[limit] += int(count or 1)
    return per_limit


for d in map(Path, sys.argv[1:]):
    runs = list(csv.DictReader(open(d / "runs.csv")))
    kinds = [k for k in ORDER if any(r["controller"] == k for r in runs)]
    print(f"## {d.name} ({len([r for r in runs if r['run'].startswith('g')])} grid runs)\n")
    print("| controller | success total [%] | P_ie [%] (n) | P_nie [%] (n) | runs outside the "
          "envelope | violation samples per limit | failures (plant-judged) | t_p [s] mean | "
          "nominal: success, min height [m], max tilt [deg], max speed [m/s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for k in kinds:
        g = [r for r in runs if r["controller"] == k and r["run"].startswith("g")]
        ok = [r for r in g if r["success"] == "1"]
        ins = [r for r in g if r["inside"] == "1"]
        out = [r for r in g if r["inside"] != "1"]
        fails = collections.Counter(r["failure_reason"] for r in g if r["success"] != "1")
        tp = [float(r["t_pass"]) for r in ok if r["t_pass"] not in ("", "nan")]
        viol = violations(g)
        outside = sum(bool(r["envelope_violations"]) for r in g)
        nom = next((r for r in runs if r["controller"] == k and r["run"] == "nominal"), None)
        nominal = (f"{'yes' if nom['success'] == '1' else 'NO ' + nom['failure_reason']}, "
                   f"{float(nom['min_height_m']):.2f}, {float(nom['max_tilt_deg']):.1f}, "
                   f"{float(nom['max_speed_m_s']):.2f}") if nom else "-"
        tp_mean = f"{sum(tp) / len(tp):.3f}" if tp else "-"
        print(f"| {k} | {pct(len(ok), len(g))} | "
              f"{pct(sum(r['success'] == '1' for r in ins), len(ins))} ({len(ins)}) | "
              f"{pct(sum(r['success'] == '1' for r in out), len(out))} ({len(out)}) | "
              f"{outside} | {', '.join(f'{a}={b}' for a, b in sorted(viol.items())) or '0'} | "
              f"{', '.join(f'{a} {b}' for a, b in fails.most_common()) or '-'} | "
              f"{tp_mean} | {nominal} |")
    print()
