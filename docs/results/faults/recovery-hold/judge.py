"""After a failsafe recovery, from the plant's true state (plant.jsonl: x = r, v, q(w,x,y,z),
omega) and the service's cycle log (serve.jsonl): max tilt, speed and min height before the
failsafe and after it, with the service's modes and phases.
    python judge.py PLANT.jsonl SERVE.jsonl"""
import json
import math
import sys

plant = [r for r in map(json.loads, open(sys.argv[1])) if "t" in r]
serve = [r for r in map(json.loads, open(sys.argv[2])) if "k" in r]


def tilt_deg(r):
    qx, qy = r["x"][7], r["x"][8]
    return math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (qx * qx + qy * qy)))))


def worst(samples):
    return (max(map(tilt_deg, samples)), max(math.hypot(*r["x"][3:6]) for r in samples),
            min(r["x"][2] for r in samples))


modes = [r["mode"] for r in serve]
failsafe_s = next(r["tick_s"] for r in serve if r["armed"] and r["mode"] != "nominal")
recovered = [r["tick_s"] for r in serve if r.get("reinitialised") and r["k"] > 0]
t0 = plant[0]["t"]
print("service modes:", {m: modes.count(m) for m in dict.fromkeys(modes)},
      "| phases:", list(dict.fromkeys(r.get("phase") for r in serve)),
      f"| failsafe at {failsafe_s:.2f} s, recovered at {recovered[:1]} s")
for label, part in (("before the failsafe:", [r for r in plant if r["t"] - t0 < failsafe_s]),
                    ("after it:           ", [r for r in plant if r["t"] - t0 >= failsafe_s])):
    tilt, speed, z = worst(part)
    print(f"plant {label} max tilt {tilt:.1f} deg, max speed {speed:.2f} m/s, min z {z:.2f} m")
