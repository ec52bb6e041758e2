"""s12's cycles.py (../s12-worst-cycle/cycles.py: every QP item of every cycle, for model.py),
with the cycle's final QP "alone" solved without `qp.penalty_escalations`: what the cycle
would have cost had it solved that QP at once, not its escalations too (which would make
the excess of an escalated cycle look smaller); each flight's record also holds the plant's
envelope metrics (`FlightResult.envelope`: min_height_m, envelope_violations, ...) and the
controller's diagnostics counts. Also checks that flightctl is the tree's.
Usage: as cycles.py (cwd = the tree, PYTHONPATH = the tree)."""
import dataclasses
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..",
                                "s12-worst-cycle"))
import cycles  # noqa: E402

import flightctl  # noqa: E402

assert os.path.abspath(flightctl.__file__).startswith(os.path.abspath(os.getcwd())), (
    flightctl.__file__)
_alone = cycles.alone


def alone(q, dx0, sol, rti, settings):
    if hasattr(settings, "penalty_escalations"):     # (a tree before it: as it is)
        settings = dataclasses.replace(settings, penalty_escalations=0)
    return _alone(q, dx0, sol, rti, settings)


_fly, _measure, LAST = cycles.fly, cycles.measure, {}


def fly(sc, c, **k):
    res = _fly(sc, c, **k)
    s = c.rti.solver
    envelope = json.loads(json.dumps(res.envelope, default=lambda v: v.tolist()))
    LAST.update(envelope=envelope, max_slack=float(res.max_slack),
                escalated_solves=getattr(s, "escalated_solves", 0),
                escalated_to_zero=getattr(s, "escalated_to_zero", 0))
    return res


def measure(*a, **k):
    out = _measure(*a, **k)
    out.update(LAST)
    return out


cycles.alone, cycles.fly, cycles.measure = alone, fly, measure
cycles.main()
