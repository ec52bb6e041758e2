"""Aperture N = 25 points: success and t_p per setting against main's full-s7 flights.

    python aperture_table.py ap002_model_innov.jsonl ap35_002_new.jsonl ... (ap00Q_*: N = 25,
    ap35_00Q_*: N = 35, Q_v 0.0Q)
"""
import csv
import json
import sys

base = {}
for n, q in ((25, "0.02"), (25, "0.05"), (35, "0.02"), (35, "0.05")):
    folder = f"aperture-N{n}-Qv{q}-estimate" + ("-st-mpc" if n == 35 else "")
    for r in csv.DictReader(open(f"../full-s7/{folder}/runs.csv")):
        if r["controller"] == "st-mpc":
            base[(n, q), r["run"]] = (r["success"] in ("1", "True"), r["failure_reason"],
                                 float(r["t_pass"]) if r["t_pass"] not in ("", "nan") else None,
                                 r["inside"] in ("1", "True"))
print("| file | N, Q_v | points | pass (main) | pass | failures "
      "| mean t_p, both pass (main / this) | P_ie points pass |")
print("|---|---|---|---|---|---|---|---|")
for path in sys.argv[1:]:
    q = (35 if "ap35" in path else 25, "0.02" if "002" in path else "0.05")
    J = [json.loads(line) for line in open(path)]
    ok = [j for j in J if j["success"]]
    ok_base = [j for j in J if base[q, j["run"]][0]]
    both = [j for j in J if j["success"] and base[q, j["run"]][0]]
    tb = sum(base[q, j["run"]][2] for j in both) / max(len(both), 1)
    tn = sum(j["t_pass"] for j in both) / max(len(both), 1)
    fails = ", ".join(f"{j['run']} {j['failure']}" for j in J if not j["success"]) or "-"
    ins = [j for j in J if base[q, j["run"]][3]]
    print(f"| {path} | {q[0]}, {q[1]} | {len(J)} | {len(ok_base)} | {len(ok)} | {fails} "
          f"| {tb:.3f} / {tn:.3f} | {sum(j['success'] for j in ins)} / {len(ins)} |")
