"""flightctl: Sensitivity-Aware Tube MPC (ST-MPC) for quadrotors with uncertain parameters.

Public API::

    scenario = flightctl.load_scenario("track-A")          # or a YAML path
    controller = flightctl.make_controller("st-mpc", scenario, horizon=25)
    u = controller.step(x, t)                              # one full RTI cycle
    controller.prediction.x, .u, .status, .rho_u, .gains, .position_tube
"""

from flightctl.controllers import CONTROLLER_KINDS, Controller, Prediction, make_controller
from flightctl.qp import SolveStatus
from flightctl.scenario import Scenario, load_scenario

__all__ = ["CONTROLLER_KINDS", "Controller", "Prediction", "Scenario", "SolveStatus",
           "load_scenario", "make_controller"]
