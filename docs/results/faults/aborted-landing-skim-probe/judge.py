"""Judge of probe.py from the plant's true state (plant.jsonl) and the service's phases
(serve.jsonl): the plant's height when the landing was aborted, its lowest height from then
until the last NAV_LAND, max tilt and speed over the flight, and the touchdown (the last
sample before z <= 1 mm: speed down and across, tilt). Pass: no ground contact before the
last landing, tilt <= 51 + 2 deg (iris_sim's limit and the judge's tolerance), speed within
5 m/s, touchdown slower than 0.5 m/s down, the plant's own failsafe (commands lost) never
flying. Usage: python judge.py OUT"""
import json
import math
import sys
from pathlib import Path

D = Path(sys.argv[1])
plant = [r for r in map(json.loads, (D / "plant.jsonl").read_text().splitlines()) if "t" in r]
serve = [r for r in map(json.loads, (D / "serve.jsonl").read_text().splitlines()) if "k" in r]


def tilt_deg(x):
    return math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x[7] ** 2 + x[8] ** 2)))))


phases = []
for r in serve:
    if r["flight_t_s"] is not None and (not phases or phases[-1][1] != r["phase"]):
        phases.append((r["flight_t_s"], r["phase"]))
spans = list(zip(phases, phases[1:] + [(math.inf, None)], strict=True))
t_abort = next(t1 for (_, p0), (t1, p1) in spans if p0 == "land" and p1 == "hold")
t_last_land = max([t for t, ph in phases if ph == "land" and t > t_abort], default=math.inf)
z_at_abort = min(plant, key=lambda r: abs(r["t"] - t_abort))["x"][2]
k_down = next(k for k, r in enumerate(plant) if r["t"] > t_abort and r["x"][2] <= 1e-3)
t_down, td = plant[k_down]["t"], plant[k_down - 1]["x"]
in_trajectory = [r["x"][2] for r in plant if any(
    t0 <= r["t"] < t1 for (t0, p0), (t1, _) in spans if p0 == "trajectory")]
result = {
    "phases": [(round(t, 2), ph) for t, ph in phases],
    "z_at_abort_m": round(z_at_abort, 3),
    "min_z_abort_to_last_land_m": round(min(r["x"][2] for r in plant
                                            if t_abort <= r["t"] < t_last_land), 3),
    "min_z_in_trajectory_m": round(min(in_trajectory), 3) if in_trajectory else None,
    "touchdown_t_s": round(t_down, 2),
    "ground_contact_before_last_land": t_down < t_last_land,
    "max_tilt_deg": round(max(tilt_deg(r["x"]) for r in plant), 1),
    "max_speed_m_s": round(max(math.hypot(*r["x"][3:6]) for r in plant), 2),
    "touchdown_down_m_s": round(-td[5], 2),
    "touchdown_across_m_s": round(math.hypot(td[3], td[4]), 2),
    "touchdown_tilt_deg": round(tilt_deg(td), 1),
    "plant_failsafe_samples": sum(r["mode"] == "failsafe" for r in plant),
}
result["pass"] = (not result["ground_contact_before_last_land"]
                  and result["max_tilt_deg"] <= 53.0 and result["max_speed_m_s"] <= 5.0
                  and result["touchdown_down_m_s"] < 0.5 and not result["plant_failsafe_samples"])
print(json.dumps(result))
