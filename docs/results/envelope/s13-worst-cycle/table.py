"""The README's table: summary.py's output for both=.. cand=.. condensed to one row per setting
x controller (flights (ok), worst excess / median both -> cand, median cycle ms both -> cand);
a setting whose base was not re-run here takes s12's published value for both
(`../s12-worst-cycle/data/table.md`, the same code for these settings; marked *).
Usage: python summary.py calib both=.. cand=.. | python table.py"""
import os
import re
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
s12 = {}
for line in open(os.path.join(HERE, "..", "s12-worst-cycle", "data", "table.md")):
    c = [x.strip() for x in line.strip().strip("|").split("|")]
    if len(c) > 5 and not c[0].startswith(("setting", "---")):
        m = re.search(r"\*\*[0-9.]+ -> ([0-9.]+)\*\*", line)
        if m:
            s12[(c[0], c[1])] = m.group(1)
print("| setting | controller | flights (ok) | **worst excess / median** both -> cand | "
      "median cycle ms both -> cand | p99 / median both -> cand |")
print("|---|---|---|---|---|---|")
for line in sys.stdin:
    c = [x.strip() for x in line.strip().strip("|").split("|")]
    if len(c) < 10 or c[0].startswith(("setting", "---")):
        continue
    b, n = c[2:6], c[6:10]
    if not n[0]:
        continue
    fl = n[0]
    if b[0]:
        ex = f"**{b[1].strip('*')} -> {n[1].strip('*')}**"
        med, p99 = f"{b[2]} -> {n[2]}", f"{b[3]} -> {n[3]}"
    else:
        ex = f"**{s12.get((c[0], c[1]), '?')}\\* -> {n[1].strip('*')}**"
        med, p99 = f"- -> {n[2]}", f"- -> {n[3]}"
    print(f"| {c[0]} | {c[1]} | {fl} | {ex} | {med} | {p99} |")
