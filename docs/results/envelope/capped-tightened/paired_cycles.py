"""Per-cycle CPU of one flight, for a paired comparison of two versions whose flights are
the same (their cycles align): infeasible_cycles.py's instrument, --repeat R flights with
the collector off, least CPU per cycle; writes OUT.npz with per cycle: feedback + prepare
CPU (ms), whether it hit infeasibility, the number of soft solves.

    PYTHONPATH=<tree> python paired_cycles.py SCENARIO KIND GRID INDEX R OUT.npz [KEY=VALUE ...]
    python paired_cycles.py --compare A.npz B.npz   # per flight: median, worst infeasible
"""
import gc
import importlib.util
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def _tool():
    path = os.path.join(HERE, "..", "infeasible-cycles", "infeasible_cycles.py")
    spec = importlib.util.spec_from_file_location("infeasible_cycles", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def fly_one(scenario, kind, grid, index, repeat, out, sets):
    import flightctl
    from flightctl.campaign.command import apply_sets, parse_sets
    from flightctl.campaign.grid import make_points, parse_grid
    from sitl.closed_loop import fly
    tool = _tool()
    sc = apply_sets(flightctl.load_scenario(scenario), parse_sets(sets))
    dp = make_points(np.array(sc.controller.param_deviation_max), parse_grid(grid))[index]
    runs = []
    for _ in range(repeat):
        c = flightctl.make_controller(kind, sc)
        cycles = tool.instrument(c)
        gc.collect()
        gc.disable()
        fly(sc, c, dp=dp)
        gc.enable()
        runs.append(cycles)
    cycles = tool.least_cpu(runs)
    np.savez(out, cpu=[c.get("feedback_ms", 0.0) + c.get("prepare_ms", 0.0) for c in cycles],
             infeasible=[tool.hit_infeasibility(c) for c in cycles],
             soft=[sum(s["soft"] for s in c.get("solves", [])) for c in cycles])


def compare(a_path, b_path):
    a, b = np.load(a_path), np.load(b_path)
    n = min(len(a["cpu"]), len(b["cpu"]))
    inf = a["infeasible"][:n] | b["infeasible"][:n]
    ma, mb = np.median(a["cpu"]), np.median(b["cpu"])
    ra, rb = a["cpu"][:n] / ma, b["cpu"][:n] / mb
    mean_a, mean_b = (ra[inf].mean(), rb[inf].mean()) if inf.any() else (0.0, 0.0)
    print(f"{os.path.basename(a_path)} vs {os.path.basename(b_path)}: cycles {len(a['cpu'])}/"
          f"{len(b['cpu'])}, infeasible {int(inf.sum())}, median ms {ma:.2f}/{mb:.2f}, "
          f"worst infeasible/median {ra[inf].max(initial=0):.2f}/{rb[inf].max(initial=0):.2f}, "
          f"mean {mean_a:.2f}/{mean_b:.2f}, "
          f"soft solves {int(a['soft'].sum())}/{int(b['soft'].sum())}")


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        s, k, g, i, r, o = sys.argv[1:7]
        fly_one(s, k, g, int(i), int(r), o, sys.argv[7:])
