"""s12's cycles.py (../s12-worst-cycle/cycles.py: every QP item of every cycle, for model.py),
with the cycle's final QP "alone" solved without `qp.penalty_escalations`: what the cycle
would have cost had it solved that QP at once, not its escalations too (which would make
the excess of an escalated cycle look smaller). Also checks that flightctl is the tree's.
Usage: as cycles.py (cwd = the tree, PYTHONPATH = the tree)."""
import dataclasses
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
    return _alone(q, dx0, sol, rti, dataclasses.replace(settings, penalty_escalations=0))


cycles.alone = alone
cycles.main()
