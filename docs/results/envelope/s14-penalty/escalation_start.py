"""The escalated re-solve's ProxQP iterations on the probe's recorded soft QPs that need a
slack at c = 1e4: c raised 10x for the slacked groups, ProxQP's mu_in and inner limit swept,
from du = 0 or from the slacked solution (du, s) with cold duals.
Usage (PYTHONPATH = the tree, cwd = the tree): python escalation_start.py A.jsonl A.npz ..."""
import dataclasses
import json
import sys

import numpy as np

sys.path.insert(0, "tests")
from test_scaled_hard_attempt import _recorded  # noqa: E402

from flightctl.config import QPSettings  # noqa: E402
from flightctl.qp import ProxQPSolver  # noqa: E402

res = {}
for jsonl, npz in zip(sys.argv[1::2], sys.argv[2::2], strict=True):
    rows = [json.loads(v) for v in open(jsonl) if v.startswith("{") and "flight" not in v]
    d = np.load(npz)
    for n, r in enumerate(rows):
        q, _ = _recorded(npz, prefix=f"q{n}_")
        for mu in (1e-3, 1e-4, 1e-5, 1e-6):
            for inner in (20, 50):
                for warm in (False, True):
                    s = ProxQPSolver(q.H.shape[0] // 4, q.C.shape[0],
                                     dataclasses.replace(QPSettings(), soft_max_iter_in=inner),
                                     float(d["slack_penalty"]), slack_group=d["group"],
                                     row_sides=(d["has_lower"], d["has_upper"]))
                    s.load(q, soft_next=True)
                    sol = s.solve(np.zeros(13), hard_first=False)
                    if sol.slack.max() <= 1e-7:
                        break
                    x = np.array(s.qp.results.x)
                    s._penalty_factor = np.where(sol.slack > 1e-7, 10.0, 1.0)
                    s.qp.settings.default_mu_in = mu
                    s.qp.update(g=s._g(q.g), l=s._rows_l(q.row_lower), u=s._rows_u(q.row_upper))
                    s.qp.solve(x if warm else s._zero, None, None)
                    slack = np.array(s.qp.results.x)[s.n_u:].max()
                    res.setdefault((mu, inner, warm), []).append(
                        (int(s.qp.results.info.iter), slack <= 1e-7, r["lp_margin"] < 0))
print("| mu_in | inner limit | start | QPs | iterations median | p90 | max | zero slack | "
      "HiGHS-feasible |")
print("|---|---|---|---|---|---|---|---|---|")
for (mu, inner, warm), v in sorted(res.items()):
    v = np.array(v, float)
    print(f"| {mu:g} | {inner} | {'slacked solution' if warm else 'du = 0'} | {len(v)} | "
          f"{np.median(v[:, 0]):.0f} | {np.percentile(v[:, 0], 90):.0f} | {v[:, 0].max():.0f} | "
          f"{int(v[:, 1].sum())} | {int(v[:, 2].sum())} |")
