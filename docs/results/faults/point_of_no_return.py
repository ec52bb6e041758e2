"""From which moment of the aperture flight can NOTHING keep the vehicle off the wall?

An independent bound for the failsafe on the aperture with a parameter error: the nominal
flight (ST-MPC, `flightctl sim`, the plant's true state every 20 ms) is taken over at each
moment t0 by an ideal controller that knows the true state and the true parameters and
may command any rotor inputs within [u_min, u_max] from t0 on (no detection delay, no
estimation error: a failsafe can only do worse). Two NLPs per moment, on the plant's
own dynamics (flightctl.model, RK4, 20 ms, true p = nominal + dp), solved with IPOPT:

* STOP: the least x reached (centre of the vehicle) over 0.8 s, ending at rest in x
  (v_x <= 0). Above the wall's face (x_range[0]) the brake cannot stop in front of it.
* PASS: the most height at the step the centre reaches the wall's face, over every such
  step within 0.8 s, not before it. Below the gap's lower edge the gap cannot be reached
  (optimistic: the climb through the 0.2 m thick wall is not asked for).

Run from the repository root:
  python docs/results/faults/point_of_no_return.py [--dp 0.02 -0.02 0 0.05] [--max-tilt-deg 60]

`--max-tilt-deg` asks for an upright way out (a failsafe must land the vehicle upright:
the unconstrained STOP flips it past 90 deg): the tilt stays below it at every step and
STOP ends with the body rates below 1 rad/s.
Prints one line per moment and the last moment from which STOP or PASS is feasible.
"""
import argparse

import casadi as ca
import numpy as np

import flightctl
from flightctl.model import continuous_dynamics, rk4
from sitl.closed_loop import fly

HORIZON_S = 0.8


def solve(x0, p, vehicle, aperture, dt, steps, mode, cross_step=None, max_tilt_deg=None):
    f = rk4(continuous_dynamics(vehicle), dt, substeps=2)
    opti = ca.Opti()
    X = opti.variable(13, steps + 1)
    U = opti.variable(4, steps)
    opti.subject_to(X[:, 0] == x0)
    for k in range(steps):
        opti.subject_to(X[:, k + 1] == f(X[:, k], U[:, k], p))
        opti.subject_to(opti.bounded(vehicle.input_min, U[:, k], vehicle.input_max))
        if max_tilt_deg is not None:    # upright: cos(tilt) = 1 - 2 (qx^2 + qy^2)
            opti.subject_to(1 - 2 * (X[7, k + 1] ** 2 + X[8, k + 1] ** 2)
                            >= np.cos(np.radians(max_tilt_deg)))
    face = aperture.x_range[0]
    if mode == "stop":
        s = opti.variable()
        for k in range(1, steps + 1):
            opti.subject_to(X[0, k] <= s)
        opti.subject_to(X[3, steps] <= 0.0)
        if max_tilt_deg is not None:    # and ends turning slowly (it can then level)
            opti.subject_to(opti.bounded(-1.0, X[10:13, steps], 1.0))
        opti.minimize(s)
    else:
        for k in range(1, cross_step):
            opti.subject_to(X[0, k] <= face)
        opti.subject_to(X[0, cross_step] >= face)
        opti.minimize(-X[2, cross_step])
    opti.set_initial(U, vehicle.hover_input)
    opti.set_initial(X, np.tile(np.asarray(x0)[:, None], (1, steps + 1)))
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "max_iter": 200,
                                                 "sb": "yes"})
    try:
        sol = opti.solve()
    except RuntimeError:
        return None
    return float(sol.value(s)) if mode == "stop" else float(sol.value(X[2, cross_step]))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", nargs=4, type=float, default=[0.02, -0.02, 0.0, 0.05])
    ap.add_argument("--every", type=int, default=2, help="every k-th 20 ms sample")
    ap.add_argument("--from-s", type=float, default=0.0, help="first moment, s")
    ap.add_argument("--crossings", type=int, default=12,
                    help="crossing steps tried for PASS from the earliest reachable one")
    ap.add_argument("--max-tilt-deg", type=float, default=None,
                    help="upright: the tilt stays below this (and STOP ends with body rates "
                         "<= 1 rad/s); default: any attitude, as the first table")
    ap.add_argument("--to-s", type=float, default=None, help="last moment, s")
    args = ap.parse_args()
    scenario = flightctl.load_scenario("aperture")
    v, a = scenario.vehicle, scenario.aperture
    dp = np.asarray(args.dp)
    nominal = fly(scenario, flightctl.make_controller("st-mpc", scenario, period_s=0.02), dp=dp)
    p = np.asarray(v.nominal_params) + dp
    dt = 0.02
    steps = int(round(HORIZON_S / dt))
    gap_low = a.center_z - a.half_height
    print(f"nominal flight: {nominal.failure_reason or 'passed'} at {nominal.t[-1] + dt:.2f} s; "
          f"wall face x = {a.x_range[0]}, gap z >= {gap_low}")
    print("t0_s  x_m    vx_m_s  z_m    | least x (stop)  | most z at the face (pass)")
    last_ok = None
    first_i = int(round(args.from_s / dt))
    for i in range(first_i, len(nominal.t), args.every):
        x0 = nominal.x[i]
        if args.to_s is not None and nominal.t[i] > args.to_s + 1e-9:
            break
        stop_x = solve(x0, p, v, a, dt, steps, "stop", max_tilt_deg=args.max_tilt_deg)
        best_z = None
        # the crossing steps the rotors can reach at all: from the present speed, at most
        # the thrust-to-weight's horizontal acceleration (full thrust, any tilt)
        a_max = 4 * v.input_max * v.thrust_coefficient * v.input_scale_rad2_s2 / v.mass_kg
        gap = a.x_range[0] - x0[0]
        first = next(j for j in range(1, steps + 1)
                     if x0[3] * j * dt + 0.5 * a_max * (j * dt) ** 2 >= gap)
        for j in range(first, min(steps, first + args.crossings - 1) + 1):
            z = solve(x0, p, v, a, dt, steps, "pass", cross_step=j,
                      max_tilt_deg=args.max_tilt_deg)
            if z is not None and (best_z is None or z > best_z):
                best_z = z
        can_stop = stop_x is not None and stop_x < a.x_range[0]
        can_pass = best_z is not None and best_z >= gap_low
        if can_stop or can_pass:
            last_ok = nominal.t[i]
        stop_txt = "-" if stop_x is None else f"{stop_x:.3f}"
        pass_txt = "-" if best_z is None else f"{best_z:.3f}"
        print(f"{nominal.t[i]:.2f}  {x0[0]:.3f}  {x0[3]:.2f}    {x0[2]:.3f}  | "
              f"{stop_txt:>6} {'ok' if can_stop else 'NO':>3}     | "
              f"{pass_txt:>6} {'ok' if can_pass else 'NO':>3}", flush=True)
    print(f"last moment with a way out: {last_ok}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
