"""The textbook stabilising terminal cost in the OCP itself (issue 14): what it does to
tracking and to the tubes.

The OCP's terminal cost factor * l_x(x_N) is replaced by 1/2 (x_N - x_ref,N)' P (x_N -
x_ref,N), P the infinite-horizon cost-to-go of the last stage's linearisation (the same
warm-started DARE as `tube_gains: infinite-tail`, `flightctl.gains.DareKernel`), in the
QP of every cycle. The gains then come from that QP with the paper's route (31): its
terminal Hessian is already the DARE. This is a patch of this script only; the product is
unchanged. One JSON line per measurement on stdout:

    python docs/results/ocp_dare_terminal.py [--samples 30]

Measured per tracking scenario, for mpc and st-mpc, with and without the patch: RMSE of
the nominal flight to the reference, and for the Fig. 5 example dp = (0.02, -0.02, 0,
0.05) the mean and max distance to the own nominal path; the coverage of st-mpc's tubes
on track-B at t = 4 s; and the aperture (N = 25, Q_v = 0.05) nominal and example flights.
"""

import argparse
import dataclasses
import json

import numpy as np

from flightctl import load_scenario, make_controller
from flightctl import rti as rti_module
from flightctl.coverage import measure_coverage
from flightctl.gains import DareKernel
from flightctl.model import QUAT
from sitl.closed_loop import fly

EXAMPLE_DP = (0.02, -0.02, 0.0, 0.05)


class DareTerminalCost:
    """The scenario's cost with the terminal block replaced by the DARE at the last stage;
    it reads the stage-(N-1) linearisation the RTI has just computed (prepare linearises
    before it builds the cost)."""

    def __init__(self, rti):
        self.base = rti.cost
        self.lin = rti.linearisation
        self.dare = DareKernel()
        self.N = rti.N

    def __getattr__(self, name):
        return getattr(self.base, name)

    def quadratic_model(self, x_bar, u_bar, ref):
        costs = self.base.quadratic_model(x_bar, u_bar, ref)
        N = self.N
        P = self.dare(self.lin.A[-1], self.lin.B[-1], costs.Hx[N - 1], costs.Hu[-1],
                      x_bar[N - 1], terminal=costs.Hx[N])
        pos, vel, quat = ref
        q_d = quat[N] if np.dot(quat[N], x_bar[N, QUAT]) >= 0 else -quat[N]
        x_ref = np.concatenate([pos[N], vel[N], q_d, np.zeros(3)])
        Hx, gx = costs.Hx.copy(), costs.gx.copy()
        Hx[N] = P
        gx[N] = P @ (x_bar[N] - x_ref)
        return dataclasses.replace(costs, Hx=Hx, gx=gx)


_original_init = rti_module.RTI.__init__


def patch(enabled: bool) -> None:
    def init(self, scenario):
        _original_init(self, scenario)
        self.cost = DareTerminalCost(self)
    rti_module.RTI.__init__ = init if enabled else _original_init


def deviation(scenario, kind, overrides):
    nominal = fly(scenario, make_controller(kind, scenario, **overrides))
    run = fly(scenario, make_controller(kind, scenario, **overrides), dp=EXAMPLE_DP)
    n = min(len(run.r), len(nominal.r))
    d = np.linalg.norm(run.r[:n] - nominal.r[:n], axis=1)
    return nominal, run, d


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=30)
    args = ap.parse_args()
    for terminal in ("ocp", "dare"):
        patch(terminal == "dare")
        for name in ("track-A", "track-A-yaw", "track-B", "track-B-yaw"):
            sc = load_scenario(name)
            for kind in ("mpc", "st-mpc"):
                nominal, run, d = deviation(sc, kind, {})
                print(json.dumps({"terminal": terminal, "scenario": name, "controller": kind,
                                  "rmse_nominal_m": nominal.rmse_to_reference_m,
                                  "example_mean_dev_m": float(d.mean()),
                                  "example_max_dev_m": float(d.max()),
                                  "example_success": run.success,
                                  "saturated_nominal": nominal.saturated_fraction}),
                      flush=True)
        sc = load_scenario("aperture")
        for kind in ("mpc", "st-mpc"):
            ov = {"horizon": 25, "weights.velocity": 0.05}
            nominal, run, d = deviation(sc, kind, ov)
            print(json.dumps({"terminal": terminal, "scenario": "aperture-N25-Qv0.05",
                              "controller": kind, "nominal_success": nominal.success,
                              "nominal_t_pass": nominal.t_pass,
                              "example_success": run.success,
                              "example_failure": run.failure_reason}), flush=True)
        r = measure_coverage(load_scenario("track-B"), "st-mpc", 4.0, args.samples)
        print(json.dumps({"terminal": terminal, "coverage": "track-B t=4", "samples":
                          r.samples, "whole": r.overall, "head": r.head, "tail": r.tail,
                          "stage_last": float(r.per_stage[-1]),
                          "worst_stage": float(r.per_stage[1:].min()),
                          "rho_max_6": float(r.rho_max[6]),
                          "rho_max_last": float(r.rho_max[-1]),
                          "rmse_nominal_m": r.rmse_nominal_m}), flush=True)


if __name__ == "__main__":
    main()
