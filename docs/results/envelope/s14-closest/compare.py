"""ProxQP's closest-feasible mode against the product's hard attempt + soft QP, offline on
the QPs harvest.py recorded (issue 11 §3).

Per recorded QP (dx0 terms already folded into g and the row bounds):
- "product": a ProxQPSolver with the flight's settings (scenario + s13's candidate, as the
  harvest flew), loaded as the flight loaded it (`soft_next` = not hard_first) and solved as
  the flight solved it (hard attempt, then the soft QP), certify_slack None. Loaded and
  solved once untimed first, so that both ProxQP objects exist and the timed solve updates
  them (equilibration fresh for this QP: the flight's was of an earlier QP);
- "closest": one hard ProxQP dense QP (rows + box, the flight's eps_abs, max_iter, max_iter_in,
  primal_infeasibility_solving), updated with the QP and solved from du = 0 like the product;
- "closest_rows": the same with the input bounds as rows multiplied by W (not the box;
  ProxQP's equilibration off, which would undo W: the least-squares shift of a bound row
  costs W^2 times a state row's), to see whether that keeps them hard;
- "closest_rows8": closest_rows with eps_primal_inf 1e-8 (ProxQP's default 1e-4) against
  false declarations of feasible QPs.
- "plain": "closest" without primal_infeasibility_solving (the same hard ProxQP, fresh
  equilibration, unscaled rows): what the mode itself changes, apart from the solver setup.
CPU: time.thread_time of solve() alone, REPS interleaved repetitions, the median per QP.
References (solvers the code does not use): quadprog's hard minimiser where HiGHS finds
the rows satisfiable (margin <= 0); quadprog's phase-1 least squares min ||r(du)||^2 over
the box (box hard) and over the box relaxed too (what ProxQP's closest mode minimises).

Usage: python compare.py OUT.jsonl NPZ... (cwd and PYTHONPATH the tree; REPS=3 env)
"""

import json
import os
import re
import sys
import time

import numpy as np
import proxsuite
import quadprog

sys.path.insert(0, "tests")
from test_declared_infeasible import _lp_margin  # noqa: E402

import flightctl  # noqa: E402
from flightctl.campaign.command import apply_sets, parse_sets  # noqa: E402
from flightctl.qp import INFINITY, CondensedQP, ProxQPSolver  # noqa: E402

CAND = ("qp.scaled_hard_attempt=true qp.hard_attempt_after_slack=true "
        "qp.untightened_soft_after_slack=true qp.soft_max_iter_in=50").split()
REPS = int(os.environ.get("REPS", "3"))
W = float(os.environ.get("W", "1e4"))
# per file and class (slack > SLACK_TOL / soft QP with zero slack / solved by the hard
# attempt), at most SAMPLE QPs, evenly spaced over the file's flights in their order
SAMPLE = int(os.environ.get("SAMPLE", "40"))


def sample(d):
    """[(flight, q)] of the file's recorded QPs, at most SAMPLE per class."""
    classes = {}
    for k in d.files:
        m = re.match(r"f(\d+)_q(\d+)_soft$", k)
        if m:
            j, i = int(m.group(1)), int(m.group(2))
            slack = float(d[f"f{j}_q{i}_slack"])
            cls = "slack" if slack > SLACK_TOL else ("soft" if bool(d[k]) else "hard")
            classes.setdefault(cls, []).append((j, i))
    chosen = []
    for items in classes.values():
        items.sort()
        idx = np.unique(np.linspace(0, len(items) - 1, min(SAMPLE, len(items))).astype(int))
        chosen += [items[t] for t in idx]
    return sorted(chosen)
SLACK_TOL = 1e-7


def scenario_of(path):
    tag = re.sub(r"-(mpc|st-mpc|st-mpc-lqr|zoro)\.npz$", "", os.path.basename(path))
    kind = re.search(r"-(mpc|st-mpc|st-mpc-lqr|zoro)\.npz$", path).group(1)
    sets = list(CAND)
    if tag.startswith("aperture-low-N25"):
        tag, sets = "aperture-low", sets + ["horizon=25", "weights.velocity=0.05"]
    return tag, kind, apply_sets(flightctl.load_scenario(tag), parse_sets(sets))


def condensed(H, g, C, lo, hi, bl, bu):
    n, m = len(g), len(lo)
    N = n // 4
    return CondensedQP(H=H, g=g, G_x0=np.zeros((n, 13)), box_lower=bl, box_upper=bu, C=C,
                       C_x0=np.zeros((m, 13)), row_lower=lo, row_upper=hi,
                       A=np.zeros((N, 13, 13)), B=np.zeros((N, 13, 4)),
                       defects=np.zeros((N, 13)), row_offset=np.zeros(m))


def row_violation(C, lo, hi, x):
    r = C @ x
    return np.maximum(0.0, np.maximum(lo - r, r - hi))


def box_violation(bl, bu, x):
    return float(max(0.0, np.max(bl - x), np.max(x - bu)))


def quadprog_hard(q):
    n = len(q.g)
    keep_lo, keep_hi = q.row_lower > -INFINITY / 2, q.row_upper < INFINITY / 2
    A = np.vstack([np.eye(n), -np.eye(n), q.C[keep_lo], -q.C[keep_hi]])
    b = np.concatenate([q.box_lower, -q.box_upper, q.row_lower[keep_lo], -q.row_upper[keep_hi]])
    return quadprog.solve_qp(q.H, -q.g, A.T, b, 0)[0]


def phase1(q, box_hard=True, reg=1e-9):
    """min ||t||^2 (+ reg ||du||^2) s.t. t >= l - C du, t >= C du - u, t >= 0 on the rows
    with a finite side; the box hard, or relaxed by its own t (box_hard False). Returns
    min ||row violation||^2 (+ box violation^2) at quadprog's minimiser, and du."""
    n = len(q.g)
    active = np.any(q.C != 0.0, axis=1) & ((q.row_lower > -INFINITY / 2)
                                           | (q.row_upper < INFINITY / 2))
    C, lo, hi = q.C[active], q.row_lower[active], q.row_upper[active]
    if not box_hard:
        C = np.vstack([C, np.eye(n)])
        lo, hi = np.concatenate([lo, q.box_lower]), np.concatenate([hi, q.box_upper])
    m = len(lo)
    kl, kh = lo > -INFINITY / 2, hi < INFINITY / 2
    G = np.zeros((n + m, n + m))
    G[:n, :n] = reg * np.eye(n)
    G[n:, n:] = np.eye(m)
    rows, b = [], []
    E = np.eye(m)
    rows.append(np.hstack([C[kl], E[kl]]))
    b.append(lo[kl])                         # C du + t >= l
    rows.append(np.hstack([-C[kh], E[kh]]))
    b.append(-hi[kh])                        # -C du + t >= -u
    rows.append(np.hstack([np.zeros((m, n)), E]))
    b.append(np.zeros(m))
    if box_hard:
        rows += [np.hstack([np.eye(n), np.zeros((n, m))]),
                 np.hstack([-np.eye(n), np.zeros((n, m))])]
        b += [q.box_lower, -q.box_upper]
    A, b = np.vstack(rows), np.concatenate(b)
    x = quadprog.solve_qp(G, np.zeros(n + m), A.T, b, 0)[0]
    du = x[:n]
    v = row_violation(q.C, q.row_lower, q.row_upper, du)
    total = float(v @ v) + (0.0 if box_hard else float(
        np.sum(np.maximum(0, q.box_lower - du) ** 2 + np.maximum(0, du - q.box_upper) ** 2)))
    return total, du


class Closest:
    """A hard ProxQP with primal_infeasibility_solving; `rows_weight`: the input bounds as
    rows scaled by it (no box, no equilibration) instead of the box."""

    def __init__(self, n, m, eps_abs, max_iter, max_iter_in, rows_weight=None,
                 eps_primal_inf=None, closest=True):
        self.w = rows_weight
        self.qp = proxsuite.proxqp.dense.QP(n, 0, m + (n if self.w else 0), self.w is None)
        s = self.qp.settings
        s.eps_abs, s.eps_rel, s.max_iter, s.max_iter_in = eps_abs, 0.0, max_iter, max_iter_in
        s.primal_infeasibility_solving = closest
        if eps_primal_inf is not None:
            s.eps_primal_inf = eps_primal_inf
        s.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
        self.n, self.done = n, False

    def load(self, q):
        if self.w:
            w = self.w
            args = dict(H=q.H, g=q.g, C=np.vstack([q.C, w * np.eye(self.n)]),
                        l=np.concatenate([q.row_lower, w * q.box_lower]),
                        u=np.concatenate([q.row_upper, w * q.box_upper]))
        else:
            args = dict(H=q.H, g=q.g, C=q.C, l=q.row_lower, u=q.row_upper,
                        l_box=q.box_lower, u_box=q.box_upper)
        if self.done:
            self.qp.update(**args, update_preconditioner=self.w is None)
        else:
            self.qp.init(**args, A=None, b=None, compute_preconditioner=self.w is None)
            self.done = True

    def solve(self):
        t0 = time.thread_time()
        self.qp.solve(np.zeros(self.n), None, None)
        cpu = time.thread_time() - t0
        r = self.qp.results
        return np.array(r.x), r.info.status.name, int(r.info.iter), cpu


def main():
    out = open(sys.argv[1], "a")
    for path in sys.argv[2:]:
        tag, kind, sc = scenario_of(path)
        d = np.load(path)
        settings = sc.controller.qp
        group, sides = d["group"], (d["has_lower"], d["has_upper"])
        c = float(d["slack_penalty"])
        for j, i in sample(d):
            p = f"f{j}_q{i}_"
            args = [d[p + k] for k in ("H", "g", "C", "lo", "hi", "bl", "bu")]
            q = condensed(*args)
            n, m = len(q.g), len(q.row_lower)
            hard_first = bool(d[p + "hard_first"])
            prod = ProxQPSolver(n // 4, m, settings, c, group, sides)
            its = (float(d["eps_abs"]), int(d["max_iter"]), int(d["max_iter_in"]))
            closest = {"closest": Closest(n, m, *its),
                       "closest_rows": Closest(n, m, *its, rows_weight=W),
                       "closest_rows8": Closest(n, m, *its, rows_weight=W,
                                                eps_primal_inf=1e-8),
                       "plain": Closest(n, m, *its, closest=False)}
            runs = {"product": [], **{k: [] for k in closest}}
            for rep in range(REPS + 1):          # rep 0 untimed: every object initialised
                prod.load(q, soft_next=not hard_first)
                t0 = time.thread_time()
                sol = prod.solve(np.zeros(13), hard_first=hard_first)
                cpu = time.thread_time() - t0
                if rep:
                    runs["product"].append((sol.du, sol.status.value, sol.iterations, cpu,
                                            float(sol.slack.max())))
                for name, solver in closest.items():
                    solver.load(q)
                    r = solver.solve()
                    if rep:
                        runs[name].append(r)
            rec = dict(file=os.path.basename(path), scenario=tag, kind=kind, flight=j, q=i,
                       hard_first=hard_first, rec_soft=bool(d[p + "soft"]),
                       rec_slack=float(d[p + "slack"]), rec_it=int(d[p + "it"]),
                       rec_cpu_ms=float(d[p + "cpu_ms"]), rec_status=str(d[p + "status"]),
                       rec_hard_status=str(d[p + "hard_status"]))
            margin = _lp_margin(q, np.zeros(13))
            rec["lp_margin"] = float(margin)
            ref = quadprog_hard(q) if margin <= 1e-9 else None
            ls_box, du_ls = phase1(q, True)
            ls_free, _ = phase1(q, False)
            rec["phase1_box_hard"], rec["phase1_box_free"] = ls_box, ls_free
            for name, rs in runs.items():
                du = rs[0][0]
                v = row_violation(q.C, q.row_lower, q.row_upper, du)
                e = dict(status=rs[0][1], it=rs[0][2],
                         cpu_ms=float(np.median([r[3] for r in rs]) * 1e3),
                         row_viol_max=float(v.max(initial=0.0)), row_viol_sq=float(v @ v),
                         box_viol=box_violation(q.box_lower, q.box_upper, du))
                if name == "product":
                    e["slack"] = rs[0][4]
                    du_prod = du
                else:
                    e["diff_product"] = float(np.max(np.abs(du - du_prod)))
                if ref is not None:
                    e["diff_quadprog"] = float(np.max(np.abs(du - ref)))
                rec[name] = e
            out.write(json.dumps(rec) + "\n")
            out.flush()
        print(f"{path}: done", flush=True)


if __name__ == "__main__":
    main()
