"""Why ProxQP declares feasible hard QPs primal infeasible, and what removes it: the failed
hard attempts recorded by `alone.py` (FAILED=...npz), each checked against references the
code did not produce, and re-solved by fresh ProxQP instances with changed data/settings.

Per QP:
- LP (HiGHS, scipy.optimize.linprog): t* = min t with every row widened by t over the box;
  feasible if t* <= 1e-7 (SLACK_TOL); quadprog's solution of the hard QP where feasible;
- whether the failed attempt's last iterate, du = 0 clipped to the box (the prepared
  guess) meets the rows within 1e-6 (a cheap feasibility check);
- fresh ProxQP runs (max_iter 20 = the hard attempt's cap; 50 gave the same in every
  case), from du = 0: `plain` (the code's settings), `rowscale` (each row and its bounds
  divided by its 2-norm before the load), `epsinf6` (eps_primal_inf 1e-6),
  `rowscale+epsinf6`, `epsinf8`, `rowscale+epsinf8`,
  `from-iterate` (warm start from the failed attempt's last iterate, plain settings),
  `noequil` (no preconditioner); status, iterations, |du - quadprog| max.
Row magnitudes: the 2-norm of C's rows per limit (row index mod R), min / median / max.

python false_declarations.py FAILED.npz [...]   -> markdown on stdout
"""

import sys
from collections import Counter, defaultdict

import numpy as np
import proxsuite
import quadprog
from scipy.optimize import linprog

INF = 1e19


def load(path):
    z = np.load(path)
    n = len({k.rsplit("_", 1)[1] for k in z.files})
    return [{k.rsplit("_", 1)[0]: z[k] for k in z.files if k.endswith(f"_{i}")} for i in range(n)]


def lp_margin(C, lo, hi, bl, bu):
    up, dn = hi < INF, lo > -INF
    A = np.vstack([C[up], -C[dn]])
    b = np.concatenate([hi[up], -lo[dn]])
    n = C.shape[1]
    res = linprog(np.r_[np.zeros(n), 1.0], A_ub=np.hstack([A, -np.ones((len(b), 1))]),
                  b_ub=b, bounds=[*zip(bl, bu, strict=True), (None, None)],
                  method="highs")
    return res.fun if res.status == 0 else np.nan


def quadprog_solve(H, g, C, lo, hi, bl, bu):
    up, dn = hi < INF, lo > -INF
    n = len(g)
    G = np.vstack([C[dn], -C[up], np.eye(n), -np.eye(n)])
    h = np.concatenate([lo[dn], -hi[up], bl, -bu])
    try:
        return quadprog.solve_qp(0.5 * (H + H.T), -g, G.T, h, 0)[0]
    except ValueError:
        return None


def violation(C, lo, hi, bl, bu, x):
    v = C @ x
    return max(float(np.max(np.maximum(v - hi, lo - v), initial=0.0)),
               float(np.max(np.maximum(x - bu, bl - x), initial=0.0)))


def proxqp(H, g, C, lo, hi, bl, bu, max_iter, eps_inf=None, x0=None, equil=True):
    qp = proxsuite.proxqp.dense.QP(len(g), 0, C.shape[0], True)
    s = qp.settings
    s.eps_abs, s.eps_rel, s.max_iter, s.max_iter_in = 1e-8, 0.0, max_iter, 20
    s.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
    if eps_inf is not None:
        s.eps_primal_inf = eps_inf
    qp.init(H, g, None, None, C, lo, hi, bl, bu, compute_preconditioner=equil)
    qp.solve(np.zeros(len(g)) if x0 is None else x0, None, None)
    r = qp.results
    return str(r.info.status).split("_", 1)[-1], int(r.info.iter), np.array(r.x)


def main():
    recs = [q for path in sys.argv[1:] for q in load(path)]
    rows = []
    norms = defaultdict(list)
    for q in recs:
        H, g, C, lo, hi, bl, bu = (q[k] for k in ("H", "g", "C", "lo", "hi", "bl", "bu"))
        N = len(g) // 4
        R = C.shape[0] // N
        nrm = np.linalg.norm(C, axis=1)
        for j in range(R):
            on = nrm[j::R] > 0
            if on.any():
                norms[j].extend(nrm[j::R][on].tolist())
        t = lp_margin(C, lo, hi, bl, bu)
        feasible = t <= 1e-7
        ref = quadprog_solve(H, g, C, lo, hi, bl, bu) if feasible else None
        out = dict(kind=str(q["kind"]), status=str(q["status"]), it=int(q["it"]), t=t,
                   feasible=feasible, slack0=bool(q["slack0"]),
                   viol_iter=violation(C, lo, hi, bl, bu, q["x"][:len(g)]),
                   viol_zero=violation(C, lo, hi, bl, bu, np.clip(0.0, bl, bu)))
        s = np.where(nrm > 0, nrm, 1.0)
        Cs = C / s[:, None]
        los, his = np.where(lo > -INF, lo / s, lo), np.where(hi < INF, hi / s, hi)
        plain, scaled = (H, g, C, lo, hi, bl, bu), (H, g, Cs, los, his, bl, bu)
        variants = {  # name: (QP data, keyword arguments of proxqp)
            "plain": (plain, {}), "rowscale": (scaled, {}),
            "epsinf6": (plain, {"eps_inf": 1e-6}), "rowscale+epsinf6": (scaled, {"eps_inf": 1e-6}),
            "epsinf8": (plain, {"eps_inf": 1e-8}), "rowscale+epsinf8": (scaled, {"eps_inf": 1e-8}),
            "from-iterate": (plain, {"x0": q["x"][:len(g)]}), "noequil": (plain, {"equil": False}),
        }
        for name, (data, kw) in variants.items():
            st, it, x = proxqp(*data, 20, **kw)
            err = (float(np.max(np.abs(x - ref))) if ref is not None and st == "SOLVED"
                   else np.nan)
            out[f"{name}@20"] = (st, it, err)
        rows.append(out)
    print(f"{len(recs)} failed hard attempts\n")
    print("| controller | status in flight | n | LP feasible | of them slack 0 in flight | "
          "iterate meets rows (1e-6) | du=0 meets rows | median iterations to the failure |")
    print("|---|---|---|---|---|---|---|---|")
    for (kind, status), grp in sorted(_group(rows, ("kind", "status")).items()):
        fe = [r for r in grp if r["feasible"]]
        print(f"| {kind} | {status} | {len(grp)} | {len(fe)} | {sum(r['slack0'] for r in fe)} | "
              f"{sum(r['viol_iter'] <= 1e-6 for r in fe)} | "
              f"{sum(r['viol_zero'] <= 1e-6 for r in fe)} | "
              f"{np.median([r['it'] for r in grp]):.0f} |")
    print("\nRe-solved by fresh ProxQP, the LP-feasible ones only: SOLVED / n, median (max) "
          "iterations of the solved, max |du - quadprog|\n")
    names = [k for k in rows[0] if "@" in k] if rows else []
    print("| controller | n | " + " | ".join(names) + " |")
    print("|---|---|" + "---|" * len(names))
    fe_rows = [r for r in rows if r["feasible"]]
    for kind, grp in sorted(_group(fe_rows, ("kind",)).items()):
        cells = []
        for nm in names:
            sol = [r[nm] for r in grp if r[nm][0] == "SOLVED"]
            its = [s[1] for s in sol]
            err = np.nanmax([s[2] for s in sol]) if sol else np.nan
            cells.append(f"{len(sol)}/{len(grp)}, {np.median(its) if its else 0:.0f} "
                         f"({max(its, default=0)}), {err:.1e}")
        print(f"| {kind[0]} | {len(grp)} | " + " | ".join(cells) + " |")
    print("\nInfeasible (LP t* > 1e-7) ones re-solved: statuses per variant @20")
    inf_rows = [r for r in rows if not r["feasible"]]
    for nm in [n for n in names if n.endswith("@20")]:
        print(f"- {nm}: {dict(Counter(r[nm][0] for r in inf_rows))}")
    print("\nRow 2-norms of C per limit index (all recorded QPs): min / median / max")
    for j, v in sorted(norms.items()):
        print(f"- row {j}: {np.min(v):.2e} / {np.median(v):.2e} / {np.max(v):.2e}")


def _group(rows, keys):
    out = defaultdict(list)
    for r in rows:
        out[tuple(r[k] for k in keys)].append(r)
    return out


if __name__ == "__main__":
    main()
