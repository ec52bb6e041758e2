"""The whole-cycle cost model of docs/results/envelope/s12-worst-cycle (model.py, cycles.py):
its fit against synthetic cycles of known costs, its per-cycle arithmetic against a cycle
costed by hand, and the recorder against the flight it records (`flightctl sim --json`)."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HERE = os.path.join(ROOT, "docs", "results", "envelope", "s12-worst-cycle")


def _model():
    spec = importlib.util.spec_from_file_location("s12_model", os.path.join(HERE, "model.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _item(kind, role, phase, it, ms, mu=0, slack=0.0):
    return [kind, role, phase, it, 0, ms, mu, slack]


def test_the_fit_recovers_known_costs_despite_outliers(tmp_path):
    """Cycles drawn with P = 1.5 ms, hard solves 0.2 + 0.06 it + 0.1 mu, soft solves
    0.8 + 0.05 it + 0.15 it ill(slack), loads 0.3 ms, and 5 % of the solves 4x slower (the
    machine's spikes): the robust fit returns the drawn coefficients."""
    m = _model()
    rng = np.random.default_rng(0)
    flights = []
    for kind in ("mpc", "zoro"):
        cycles = []
        for _ in range(300):
            it, mu = int(rng.integers(2, 30)), int(rng.integers(0, 4))
            hard = 0.2 + 0.06 * it + 0.1 * mu
            items = [_item("q", "h", "t", it, hard * (4.0 if rng.random() < 0.05 else 1.0), mu),
                     _item("l", "h", "p", 0, 0.3)]
            if rng.random() < 0.4:
                sit, slack = int(rng.integers(10, 60)), float(10 ** rng.uniform(-4, 0))
                soft = 0.8 + 0.05 * sit + 0.15 * sit * m._ill(slack)
                items.append(_item("q", "s", "t", sit, soft * (4.0 if rng.random() < 0.05
                                                               else 1.0), 0, slack))
            rest = 1.5 + 0.01 * rng.standard_normal()
            total = rest + sum(i[5] for i in items)
            cycles.append(dict(prep=total / 2, fb=total / 2, items=items, rel=0, slack=0.0,
                               alone=["n", 0, 0, "none", 0, 0.0]))
        flights.append(dict(kind=kind, dp=None, scenario="dive", sets=[], success=True,
                            cycles=cycles))
    path = tmp_path / "synthetic.jsonl"
    path.write_text("".join(json.dumps(f) + "\n" for f in flights))
    calib = m.fit([str(path)])
    np.testing.assert_allclose(calib["solve"]["dive|h"]["coef"][:3], [0.2, 0.06, 0.1],
                               rtol=0.02, atol=2e-3)
    np.testing.assert_allclose(
                               [calib["solve"]["dive|s"]["coef"][k] for k in (0, 1, 3)],
                               [0.8, 0.05, 0.15], rtol=0.02, atol=5e-3)
    assert abs(calib["P"]["dive|mpc"] - 1.5) < 0.01
    assert abs(calib["other"]["dive|lh0"] - 0.3) < 1e-12


def test_a_cycle_costed_by_hand():
    """A tightened QP declared infeasible (hard attempt 20 iterations), the soft QP with zero
    slack (40), its final QP solved alone in 15: modelled cycle P + loads + test + the two
    solves; the excess is the attempt, the soft load and the soft QP less the alone solve."""
    m = _model()
    calib = {"P": {"dive|st-mpc": 2.0},
             "solve": {"dive|h": {"coef": [0.1, 0.05, 0.2, 0.0], "n": 1000},
                       "dive|s": {"coef": [0.5, 0.04, 0.0, 0.1], "n": 1000}},
             "other": {"dive|lh0": 0.07, "dive|ls1": 0.6, "dive|cP0": 0.01}}
    cycle = dict(prep=0, fb=0, rel=0, slack=0.0, alone=["h", 15, 10, "PROXQP_SOLVED", 1, 0.0],
                 items=[_item("c", "P", "t", 0, 0.0), _item("q", "h", "t", 20, 0.0, 2),
                        _item("l", "s", "f", 1, 0.0), _item("q", "s", "t", 40, 0.0, 0, 0.0),
                        _item("l", "h", "p", 0, 0.0)])
    f = dict(kind="st-mpc", dp=None, scenario="dive", sets=[], cycles=[cycle])
    total, at_once, met = m.Model(calib).flight(f)[0, :3]
    hard, soft, alone = 0.1 + 0.05 * 20 + 0.2 * 2, 0.5 + 0.04 * 40, 0.1 + 0.05 * 15 + 0.2 * 1
    assert met == 1.0
    np.testing.assert_allclose(total, 2.0 + 0.01 + hard + 0.6 + soft + 0.07)
    np.testing.assert_allclose(total - at_once, hard + 0.6 + soft - alone)


def test_the_recorder_flies_the_flight_the_simulator_flies(tmp_path):
    """cycles.py wraps the solver and re-solves each cycle's final QP alone outside it: the
    flight must be `flightctl sim`'s to the bit, and its soft items' slacks the slacks the
    simulator records for those cycles."""
    env = dict(os.environ, PYTHONPATH=ROOT)
    sets = ["horizon=25", "weights.velocity=0.05"]
    out = subprocess.run([sys.executable, os.path.join(HERE, "cycles.py"), "aperture-low",
                          "st-mpc-lqr", "nominal", *sets], capture_output=True, text=True,
                         env=env, cwd=ROOT, check=True).stdout
    rec = json.loads(out.splitlines()[0])
    sim = tmp_path / "sim.json"
    subprocess.run([sys.executable, "-m", "flightctl.cli", "sim", "--scenario", "aperture-low",
                    "--controller", "st-mpc-lqr", *[a for s in sets for a in ("--set", s)],
                    "--json", str(sim)], capture_output=True, env=env, cwd=ROOT, check=True)
    ref = json.loads(sim.read_text())
    np.testing.assert_array_equal(np.round(np.asarray(ref["r"]), 12), np.asarray(rec["r"]))
    n_soft = 0
    for c, slack in zip(rec["cycles"], ref["slack"], strict=False):
        q = [i for i in c["items"] if i[0] == "q"]
        if q and q[-1][1] == "s":
            n_soft += 1
            assert abs(q[-1][7] - max(slack)) <= 1e-3 * max(1.0, max(slack)) + 1e-12
    assert n_soft >= 3
