"""Table of sorties.jsonl: main before the change against the change, per sortie.
Run from this folder:  python summarise.py > table.md"""
import json

rows = [json.loads(line) for line in open("sorties.jsonl")]
by = {}
for r in rows:
    by.setdefault((r["scenario"], r["controller"], tuple(r["dp"])), {})[r["label"]] = r


def cell(r):
    outcome = "ok" if r["success"] else r["failure"]
    td = r["touchdown_down_m_s"]
    td = "-" if td is None else f"{abs(td):.2f}"
    return f"{outcome} / {r['qp_failures']} / {td} / {r['p_error'][3]:+.3f}"


print("| scenario | controller | dp (gx, gy, gz m, m_p kg) | before: outcome / QP failures / "
      "touchdown down m/s / final m_p error kg | with the change |")
print("|---|---|---|---|---|")
for (scenario, controller, dp), v in by.items():
    before, after = cell(v["main"]), cell(v["s12-int"])
    print(f"| {scenario} | {controller} | {dp} | {before} | {after} |")
ok = {label: sum(r["success"] for r in rows if r["label"] == label)
      for label in ("main", "s12-int")}
n = len(by)
print(f"\nsuccesses: before {ok['main']} of {n}, with the change {ok['s12-int']} of {n}")
