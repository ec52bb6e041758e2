"""The plant's true state over the flight (plant.jsonl: x = r(3), v(3), q(w,x,y,z), omega(3)),
and the service's view (serve.jsonl: re-initialisations, estimate states)."""
import json
import math
import sys
from pathlib import Path

D = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent)
plant = [r for r in map(json.loads, (D / "plant.jsonl").read_text().splitlines()) if "t" in r]
serve = [r for r in map(json.loads, (D / "serve.jsonl").read_text().splitlines()) if "k" in r]


def tilt_deg(r):
    qx, qy = r["x"][7], r["x"][8]
    return math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (qx * qx + qy * qy)))))


print(f"plant: {len(plant)} samples, {plant[0]['t']:.2f}-{plant[-1]['t']:.2f} s; "
      f"max tilt {max(map(tilt_deg, plant)):.1f} deg; min z {min(r['x'][2] for r in plant):.3f} m;"
      f" max speed {max(math.hypot(*r['x'][3:6]) for r in plant):.2f} m/s; "
      f"final z {plant[-1]['x'][2]:.3f} m, tilt {tilt_deg(plant[-1]):.1f} deg")
reinit = [r for r in serve if r.get("reinitialised")]
print(f"service: {len(serve)} cycles, {len(reinit)} re-initialised "
      f"(flight times {[round(r['flight_t_s'] or -1, 2) for r in reinit][:12]}...)")
modes = {}
for r in serve:
    modes[r["mode"]] = modes.get(r["mode"], 0) + 1
print(f"service modes: {modes}")
outcome = json.loads((D / "outcome.json").read_text())
print("sitl outcome:", {k: outcome.get(k) for k in ("outcome", "event", "rmse_m", "bad_commands")
                        if k in outcome} or outcome)
