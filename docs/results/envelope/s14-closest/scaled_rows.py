"""closest_rows (compare.py: input bounds as rows x W, no equilibration) with the state rows
divided by their 2-norms as well (qp.scaled_hard_attempt's scaling), on the recorded QPs that
compare.py measured: does a better-conditioned problem make the closest mode terminate and
cost less? Usage: python scaled_rows.py COMPARE.jsonl QPS_DIR [CLASS] > data/scaled_rows.txt"""

import json
import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from compare import Closest, W, box_violation, condensed, phase1, row_violation  # noqa: E402

rows = [json.loads(line) for line in open(sys.argv[1])]
want = sys.argv[3] if len(sys.argv) > 3 else "slack"
files, out = {}, []
for r in rows:
    c = "slack" if r["rec_slack"] > 1e-7 else ("soft" if r["rec_soft"] else "hard")
    if c != want:
        continue
    d = files.setdefault(r["file"], np.load(f"{sys.argv[2]}/{r['file']}"))
    p = f"f{r['flight']}_q{r['q']}_"
    q = condensed(*[d[p + k] for k in ("H", "g", "C", "lo", "hi", "bl", "bu")])
    norm = np.linalg.norm(q.C, axis=1)
    norm = np.where(norm > 0, norm, 1.0)
    big = np.abs(q.row_lower) > 1e19, np.abs(q.row_upper) > 1e19
    qs = condensed(q.H, q.g, q.C / norm[:, None], np.where(big[0], q.row_lower, q.row_lower / norm),
                   np.where(big[1], q.row_upper, q.row_upper / norm), q.box_lower, q.box_upper)
    n, m = len(q.g), len(q.row_lower)
    s = Closest(n, m, float(d["eps_abs"]), int(d["max_iter"]), int(d["max_iter_in"]),
                rows_weight=W)
    s.load(qs)
    s.solve()
    s.load(qs)
    du, status, it, cpu = s.solve()
    v = row_violation(q.C, q.row_lower, q.row_upper, du)
    vs = row_violation(qs.C, qs.row_lower, qs.row_upper, du)
    ls_scaled, _ = phase1(qs, True)
    out.append((status, it, cpu * 1e3, r["closest_rows"]["it"], r["closest_rows"]["cpu_ms"],
                r["product"]["it"], r["product"]["cpu_ms"],
                box_violation(q.box_lower, q.box_upper, du),
                float(vs @ vs) / ls_scaled if ls_scaled > 1e-12 else 1.0, float(v.max(initial=0))))
st = [o[0] for o in out]
a = np.array([o[1:] for o in out], float)
print(f"{len(out)} {want} QPs; state rows scaled, bounds as rows x {W:g}: ended "
      f"{sum(x.startswith('PROXQP_SOLVED') for x in st)} "
      f"({st.count('PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE')} closest)")
for name, col in (("iterations", 0), ("CPU ms", 1)):
    for label, k in (("scaled", col), ("closest_rows (unscaled)", col + 2), ("product", col + 4)):
        print(f"  {name} {label}: median {np.median(a[:, k]):.2f} "
              f"p99 {np.percentile(a[:, k], 99):.2f} max {a[:, k].max():.2f}")
print(f"  max box violation {a[:, 6].max():.1e}; scaled-row violation^2 / its phase-1 min: "
      f"median {np.median(a[:, 7]):.3f} max {a[:, 7].max():.3f}")
