"""Per-cycle comparison of aperture flights (ST-MPC with/without estimation, MPC with).

python docs/results/estimation/heavy-aperture-st-mpc/percycle.py --dp 0 -0.02 -0.01 0.1 \
    --cycles 16 [--set key=value ...]

For each flight, per cycle: t, z, u sent, status of the feedback QP, whether the untightened
re-solve flew (relaxed), the aperture slack, the largest tightening rho_u of the QP that was
solved, its first-stage rho (stage 1), how many input bounds the plan holds active (and how
many of those only because of the tightening), p_hat's m_p and W's m_p half-width.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from flightctl import load_scenario, make_controller
from sitl.closed_loop import fly

TOL = 1e-7


def flight(kind: str, estimate: bool, dp, sets: dict, cycles: int) -> tuple[list[dict], object]:
    scenario = load_scenario("aperture")
    overrides = dict(sets)
    overrides["estimation.enabled"] = estimate
    controller = make_controller(kind, scenario, **overrides)
    rows: list[dict] = []

    def on_cycle(t, x, u, ctrl):
        pred = ctrl.prediction
        qp = ctrl.rti.prepared_solved  # set below by the hook
        sol = ctrl._solution[0]
        mu = np.abs(sol.box_multipliers)
        active = mu > TOL
        tightened_only = active & (qp.rho_u > 1e-9)
        rows.append({
            "t": round(t, 3), "z": float(x[2]), "x": float(x[0]), "u": np.round(u, 3).tolist(),
            "status": pred.status.value, "relaxed": bool(ctrl.rti.last_solve_relaxed),
            "slack": float(pred.slack.max()) if pred.slack is not None and len(pred.slack) else 0.0,
            "rho_solved_max": float(qp.rho_u.max()),
            "rho_solved_1": np.round(qp.rho_u[1], 3).tolist(),
            "rho_next_max": float(pred.rho_u.max()),
            "active_bounds": int(active.sum()), "tightened_only": int(tightened_only.sum()),
            "m_hat": float(pred.p_hat[3]), "w_half_m": float(np.sqrt(pred.param_weight[3, 3])),
            "w_half_g": np.round(np.sqrt(np.diag(pred.param_weight)[:3]), 4).tolist(),
            "iters": int(pred.qp_iterations),
            "defect_v": ctrl.rti.solved_defect, "model_m": ctrl.rti.solved_m,
            "model_changes": ctrl.diagnostics.model_changes,
        })

    # keep a reference to the QP the feedback solved (prepare replaces rti.prepared)
    original_prepare = controller._prepare

    def hooked(shift_stages):
        rti = controller.rti
        if controller._fed is not None:     # a cycle's preparation (not a re-convergence)
            rti.prepared_solved = rti.prepared
            lin = rti.linearisation
            # the solved QP's dynamics defects (guess vs its own model; stages 0..N-2, the
            # last one is the shift's held stage) and its model's m_p
            rti.solved_defect = float(np.abs(lin.x_next[:-1, 3:6]
                                             - rti.prepared.x_bar[1:-1, 3:6]).max())
            rti.solved_m = float(lin.p_in[0, 3])
        original_prepare(shift_stages)

    controller._prepare = hooked
    result = fly(scenario, controller, dp=dp, on_cycle=on_cycle)
    return rows, result


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", nargs=4, type=float, required=True)
    ap.add_argument("--cycles", type=int, default=16)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--flights", default="st-mpc:est,st-mpc:no,mpc:est,st-mpc:est-mc2",
                    help="kind:est|no|est-mc2 (est-mc2: estimation.model_change_iterations 2)")
    ap.add_argument("--json")
    args = ap.parse_args()
    sets = {}
    for item in args.set:
        k, v = item.split("=", 1)
        sets[k] = json.loads(v) if v[:1] in "[{0123456789-tf" else v
    out = {}
    for spec in args.flights.split(","):
        kind, est = spec.split(":")
        extra = dict(sets)
        if est == "est-mc2":
            extra["estimation.model_change_iterations"] = 2
        rows, res = flight(kind, est != "no", args.dp, extra, args.cycles)
        out[spec] = {"success": res.success, "failure": res.failure_reason, "t_pass": res.t_pass,
                     "rows": rows}
        print(f"## {kind} {est}: success={res.success} "
              f"({res.failure_reason}) t_pass={res.t_pass} saturated={res.saturated_fraction:.3f}")
        print("| t s | z m | u sent | status | relaxed | slack | rho max (solved QP) | rho stage1 "
              "(solved) | active bounds (tightened-only) | model m_p of solved QP | its max "
              "velocity defect m/s | m_hat after | W half m_p after | re-converged |")
        print("|" + "---|" * 14)
        for r in rows[:args.cycles]:
            print(f"| {r['t']:.2f} | {r['z']:.3f} | {r['u']} | {r['status']} | {int(r['relaxed'])} "
                  f"| {r['slack']:.3f} | {r['rho_solved_max']:.3f} | {r['rho_solved_1']} | "
                  f"{r['active_bounds']} ({r['tightened_only']}) | {r['model_m']:.4f} | "
                  f"{r['defect_v']:.4f} | {r['m_hat']:.4f} | {r['w_half_m']:.4f} | "
                  f"{r['model_changes']} |")
        print()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f)


if __name__ == "__main__":
    main()
