"""Side by side: points_base.jsonl (e68563d) and points_new.jsonl (this branch)."""
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent


def rows(name):
    out, sc = {}, None
    for line in (HERE / name).read_text().splitlines():
        if not line.startswith("{"):
            continue
        d = json.loads(line)
        if "scenario" in d:
            sc = d["scenario"]
        else:
            out[(sc, d["kind"])] = d
    return out


base, new = rows("points_base.jsonl"), rows("points_new.jsonl")
print("| track (point) | controller | max dev. base [m] | max dev. new [m] | RMSE base / new [m] |")
print("|---|---|---|---|---|")
for (sc, kind), b in base.items():
    n = new[(sc, kind)]
    point = "g0449" if sc.startswith("track-B") else "g0377"
    print(f"| {sc} ({point}) | {kind} | {b['max']:.5f} | {n['max']:.5f} | "
          f"{b['rmse']:.5f} / {n['rmse']:.5f} |")
