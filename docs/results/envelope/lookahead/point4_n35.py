"""Grid point 4 of the coarse N = 35, Q_v = 0.05 grid, the one ST-MPC loses with the
look-ahead (README, "N = 35"): ST-MPC under the variants. Output: point4_n35.txt."""
from flightctl.campaign.command import apply_sets
from flightctl.campaign.tasks import RunSpec, run_flight
from flightctl.scenario import load_scenario

base = apply_sets(load_scenario("aperture"), {"horizon": 35, "weights.velocity": 0.05})
dp = (-0.02, -0.02, 0.0, 0.0)
for name, sets in [("main", {"aperture_lookahead_s": 0.0, "task_tube_gains": "input-tubes"}),
                   ("la0.1", {"task_tube_gains": "input-tubes"}),
                   ("all-stages only", {"aperture_lookahead_s": 0.0}),
                   ("final", {}), ("final la0.2", {"aperture_lookahead_s": 0.2}),
                   ("final la0.05", {"aperture_lookahead_s": 0.05})]:
    for kind in ("st-mpc",):
        row = run_flight(apply_sets(base, sets), RunSpec(kind, "g0004", 4, dp, False))["row"]
        print(name, kind, row["success"], row["failure_reason"], row["t_pass"],
              round(row["max_tilt_deg"], 1), row["max_slack"], flush=True)
