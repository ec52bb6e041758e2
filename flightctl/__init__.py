"""flightctl: Sensitivity-Aware Tube MPC (ST-MPC) for quadrotors with uncertain parameters.

Public API::

    scenario = flightctl.load_scenario("track-A")          # or a YAML path
    controller = flightctl.make_controller("st-mpc", scenario, horizon=25)
    u = controller.step(x, t)                              # one full RTI cycle
    controller.prediction.x, .u, .status, .rho_u, .gains, .position_tube
"""

import os

from flightctl._version import __version__

# The matrices of one cycle are small (13 x 13 to 100 x 100): BLAS threads only add wake-up
# latency, and on a loaded 2-core machine oversubscription makes each call 10-100x slower.
# This takes effect only if numpy is not imported yet; set the variables yourself otherwise.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from flightctl.controllers import CONTROLLER_KINDS, Controller, Prediction, make_controller  # noqa: E402
from flightctl.qp import SolveStatus  # noqa: E402
from flightctl.scenario import Scenario, load_scenario  # noqa: E402

__all__ = ["__version__", "CONTROLLER_KINDS", "Controller", "Prediction", "Scenario", "SolveStatus",
           "load_scenario", "make_controller"]
