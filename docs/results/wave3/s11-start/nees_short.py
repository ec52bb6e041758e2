"""s10-consistency's nees_closed_loop.py on the first DURATION s of the scenario (default
3 s: the start transient, cycles 0-150, is what this folder measures), same arguments:

    DURATION=3 PYTHONPATH=<tree> python nees_short.py OUT SCENARIO KIND POINTS VARIANT [NOISE]
"""

import dataclasses
import os
import runpy
import sys

import flightctl.scenario as scenario

HERE = os.path.dirname(os.path.abspath(__file__))
_load = scenario.load_scenario


def _short(*a, **k):
    return dataclasses.replace(_load(*a, **k), duration_s=float(os.environ.get("DURATION", 3)))


scenario.load_scenario = _short
sys.argv[0] = os.path.join(HERE, "../s10-consistency/nees_closed_loop.py")
runpy.run_path(sys.argv[0], run_name="__main__")
