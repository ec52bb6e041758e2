"""The table of callgrind_one.py's run: instructions per counted solve (the dump its second
marker wrote), per QP and method, and the ratio to the product's.
Usage: python callgrind_table.py CG_OUT ORDER.txt"""
import glob
import re
import sys


def instructions(path):
    with open(path) as fh:
        for line in fh:
            if line.startswith(("summary:", "totals:")):
                return int(line.split()[1])
    raise ValueError(f"no totals in {path}")


parts = {}
for path in glob.glob(sys.argv[1] + "*"):
    m = re.search(r"\.(\d+)$", path)
    if m:
        parts[int(m.group(1))] = instructions(path)
rows = []
for line in open(sys.argv[2]):
    m = re.match(r"dump (\d+): (q\d) \((.*)\) (\S+) (\S+) (\d+) iterations", line)
    if m:
        rows.append((m.group(2), m.group(3), m.group(4), m.group(5), int(m.group(6)),
                     parts[int(m.group(1))]))
print("| QP | recorded as | method | status | iterations | instructions (M) | / product |")
print("|---|---|---|---|---|---|---|")
product = {}
for q, src, name, status, it, ir in rows:
    if name == "product":
        product[q] = ir
    print(f"| {q} | {src} | {name} | {status} | {it} | {ir / 1e6:.1f} | "
          f"{ir / product[q]:.2f} |")
