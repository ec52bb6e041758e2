"""Keep of nees_closed_loop.py's JSON lines what summarise.py and this README use: per
flight the NEES series (4 significant digits), the first 26 cycles' err and std, jumps,
success, load (summarise.py's "25..end" column then covers cycle 25 only: ignore it).

    python compact.py IN.jsonl > OUT.compact.jsonl
"""
import json
import sys

KEEP = ("scenario", "kind", "point", "dp", "variant", "noise", "success", "nees", "jumps",
        "model_error_rms", "model_error_lag1", "model_error_max", "wall_s", "load")
for line in open(sys.argv[1]):
    r = json.loads(line)
    out = {k: r[k] for k in KEEP if k in r}
    out["nees"] = [float(f"{v:.4g}") for v in r["nees"]]
    out["err_first50"] = [[float(f"{v:.4g}") for v in e] for e in r["err"][:26]]
    out["std_first50"] = [[float(f"{v:.4g}") for v in e] for e in r["std"][:26]]
    print(json.dumps(out))
