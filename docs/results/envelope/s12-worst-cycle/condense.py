"""The README's table from `model.py table ... base=DIR other=DIR`: base -> other per column.
Usage: python model.py table calib.json base=A both=B | python condense.py"""
import sys

print("| setting | controller | flights (ok) | infeasible cycles (> 1.5x median) | "
      "worst infeasible cycle / median | **worst excess / median** | "
      "s11 proxy: worst (excess) / (median it + 1) |")
print("|---|---|---|---|---|---|---|")
for line in sys.stdin:
    c = [x.strip() for x in line.strip().strip("|").split("|")]
    if c[0] in ("setting", "") or c[0].startswith("---"):
        continue
    a, b = c[3:7], c[7:11]
    ok = c[2].split(") ")[0] + ")"
    print(f"| {c[0]} | {c[1]} | {ok} | {a[0]} -> {b[0]} | {a[1]} -> {b[1]} | "
          f"**{a[2]} -> {b[2]}** | {a[3]} -> {b[3]} |")
