"""Nominal flights of the given scenarios, one markdown row per controller.

Usage: python docs/results/envelope/nominal_flights.py aperture-low,dive,...
"""

import sys

import flightctl
from sitl.closed_loop import fly

for name in sys.argv[1].split(","):
    sc = flightctl.load_scenario(name)
    for kind in ("mpc", "st-mpc", "zoro"):
        c = flightctl.make_controller(kind, sc)
        r = fly(sc, c)
        e = r.envelope
        bad = {k: n for k, n in e["envelope_violations"].items() if n} or "none"
        ok = "yes" if r.success else f"no: {r.failure_reason}"
        t_pass = "" if r.t_pass is None else f"{r.t_pass:.2f}"
        print(f"| {name} | {kind} | {ok} | {t_pass} | {e['min_height_m']:.2f} | "
              f"{e['max_tilt_deg']:.1f} | {e['max_speed_m_s']:.2f} | {bad} | "
              f"{r.max_slack:.1e} | {c.diagnostics.solver_failures} |", flush=True)
