"""A fault flight judged from the plant's true state alone (plant.jsonl of `flightctl sitl`):
the max tilt after the fault time, and the touchdown (the last sample before z <= 1 mm):
speed down and across, tilt. Usage: python judge_fault.py PLANT.jsonl FAULT_T_S"""
import json
import math
import sys

plant = [r for r in map(json.loads, open(sys.argv[1])) if "t" in r]
fault_t = float(sys.argv[2])


def tilt_deg(x):
    return math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x[7] ** 2 + x[8] ** 2)))))


after = [r for r in plant if r["t"] >= fault_t]
k = next((k for k, r in enumerate(plant) if r["t"] > fault_t and r["x"][2] <= 1e-3), None)
out = {"max_tilt_after_fault_deg": round(max(tilt_deg(r["x"]) for r in after), 1),
       "min_z_m": round(min(r["x"][2] for r in after), 3)}
if k is None:
    out["touchdown"] = None
else:
    x = plant[k - 1]["x"]
    out["touchdown"] = {"t_s": round(plant[k]["t"], 2), "down_m_s": round(-x[5], 3),
                        "across_m_s": round(math.hypot(x[3], x[4]), 3),
                        "tilt_deg": round(tilt_deg(x), 1)}
print(json.dumps(out))
