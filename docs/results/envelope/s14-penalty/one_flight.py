"""One track-keep-out flight's true states saved (run-to-run comparison of two trees or runs).
Usage (cwd = PYTHONPATH = the tree): python one_flight.py KIND dp1,dp2,dp3,dp4 OUT.npy"""
import sys

import numpy as np

import flightctl
from sitl.closed_loop import fly

sc = flightctl.load_scenario("track-keep-out")
c = flightctl.make_controller(sys.argv[1], sc)
res = fly(sc, c, dp=[float(v) for v in sys.argv[2].split(",")])
np.save(sys.argv[3], np.asarray(res.x))
print(flightctl.__file__)
