"""The three heavy points at Q_v = 0.02 and 0.05: model_change_iterations / threshold sweep.

python docs/results/estimation/heavy-aperture-st-mpc/sweep.py > sweep.txt
Columns: Q_v, iterations, threshold, then per point: outcome and t_p, untightened re-solves
(rs), re-converging preparations (mc).
"""

from flightctl import load_scenario, make_controller
from sitl.closed_loop import fly

POINTS = {"g0185": [0, -0.02, -0.01, 0.1], "g0191": [0, -0.02, 0, 0.1],
          "g0437": [0.02, 0.02, -0.01, 0.1]}


def main() -> None:
    sc = load_scenario("aperture")
    for qv in (0.02, 0.05):
        for it, thr in [(0, 0.1), (2, 0.1), (2, 0.02), (3, 0.1), (4, 0.1), (2, 0.0)]:
            cells = []
            for name, dp in POINTS.items():
                c = make_controller("st-mpc", sc, **{
                    "estimation.enabled": True, "weights.velocity": qv,
                    "estimation.model_change_iterations": it,
                    "estimation.model_change_threshold": thr})
                r = fly(sc, c, dp=dp)
                outcome = f"pass {r.t_pass:.2f}" if r.success else "FAIL"
                cells.append(f"{name} {outcome} rs={c.diagnostics.relaxed_solves} "
                             f"mc={c.diagnostics.model_changes}")
            print(qv, it, thr, " | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
