"""Side by side: points_base.jsonl (e68563d), points_new.jsonl (this branch) and
points_learning.jsonl (this branch, estimation.tube_learning: estimator-gain)."""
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
learning = rows("points_learning.jsonl")
print("| track (point) | controller | max dev. base [m] | new [m] | new + tube_learning [m] "
      "| RMSE base / new / + tube_learning [m] |")
print("|---|---|---|---|---|---|")
for (sc, kind), b in base.items():
    n, le = new[(sc, kind)], learning[(sc, kind)]
    point = "g0449" if sc.startswith("track-B") else "g0377"
    print(f"| {sc} ({point}) | {kind} | {b['max']:.5f} | {n['max']:.5f} | {le['max']:.5f} | "
          f"{b['rmse']:.5f} / {n['rmse']:.5f} / {le['rmse']:.5f} |")
