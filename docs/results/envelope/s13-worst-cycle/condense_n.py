"""`model.py table calib.json A=DIR B=DIR C=DIR ...` condensed for any number of versions: per
setting x controller the flights (ok), and per version the infeasible cycles (of them > 1.5x
the median) and the worst excess / median (the issue's figure).
Usage:
    python ../s12-worst-cycle/model.py table calib.json A=.. B=.. | python condense_n.py A B .."""
import sys

names = sys.argv[1:]
print("| setting | controller | flights (ok) | " + " | ".join(
    f"{n}: infeasible cycles (> 1.5x) | {n}: **worst excess / median**" for n in names) + " |")
print("|---|---|---|" + "---|---|" * len(names))
for line in sys.stdin:
    c = [x.strip() for x in line.strip().strip("|").split("|")]
    if c[0] in ("setting", "") or c[0].startswith("---"):
        continue
    fl = c[2].split(") ")
    cells = []
    for k in range(len(names)):
        e = c[3 + 4 * k: 7 + 4 * k]
        cells.append(f"{e[0]} | **{e[2]}**" if e and e[0] else " | ")
    print(f"| {c[0]} | {c[1]} | {fl[0].strip()}{')' if not fl[0].endswith(')') else ''} | "
          + " | ".join(cells) + " |")
