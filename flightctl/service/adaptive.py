"""The service's side of online parameter estimation (issue 13, `serve --estimate`).

The controller's estimator (`flightctl.estimation`) pairs consecutive state estimates with
the commands in effect between them. In `flightctl sim` that is trivial (one period, the
command at once); in the service it is what the loop really had:

* **The estimates' own clock.** A sample runs from one accepted ODOMETRY to the next on
  its `time_usec` (the vehicle's clock), not on the loop's: at 200 Hz odometry and a
  50 Hz loop consecutive estimates are 15, 20 or 25 ms apart, and a cycle without a new
  estimate (the last command repeated) makes a 40 ms sample.
* **The command actually sent, when the vehicle has it.** The command sent after reading
  an estimate measured at t takes effect at t + latency + (sent - read); before that the
  previous command holds (`CommandTimeline`, two input segments per sample). The latency
  is the estimate source's configured `estimate.latency_s` (as PX4's EKF2_EV_DELAY) plus
  how much later than its fastest recent delivery this estimate was read (the loop clock
  minus the estimate's time, against its minimum over `OFFSET_WINDOW` estimates: the
  clock offset cancels).
* **The failsafe's commands pause it.** LEVEL and DESCEND fly the regulator on the
  freshest attitude, usually because the ODOMETRY stream is gone or invalid: there are no
  consecutive valid estimates to pair, and the regulator's commands would have to be fed
  back into the controller's preparation, which does not run. The estimator keeps p_hat
  and its covariance and starts a new chain of samples at the next feedback (a payload
  change during the failsafe is then found by its jump test). It is paused, not reset:
  a failsafe tells nothing about the payload, and a reset would re-open the tubes to the
  prior box for the cycles right after a recovery. The same while the vehicle says its
  own failsafe flies (HEARTBEAT system_status CRITICAL or worse: PX4's offboard loss,
  `flightctl sitl`'s command timeout): it ignores our commands then.
* **Noise.** The estimate source's `estimate.noise_std` (r, v, q, w) enters the
  estimator's innovation covariance (`ParameterEstimator`, odometry_noise_std).
"""

from __future__ import annotations

from collections import deque

import numpy as np

OFFSET_WINDOW = 50
"""Estimates over which the fastest delivery (min of read time - measured time) is taken."""


class EstimatorFeed:
    """Tells the controller, once per cycle after the command went out, what the
    estimator's sample really was (`Controller.observed`) or that it must pause
    (`Controller.estimation_gap`)."""

    def __init__(self, latency_s: float):
        self.latency_s = latency_s
        self._offsets: deque[float] = deque(maxlen=OFFSET_WINDOW)
        self.paused_cycles = 0      # the failsafe's commands went out
        self.ground_cycles = 0      # the estimate on or just above the floor

    def after_send(self, controller, ran: bool, estimate, read_s: float, sent_s: float,
                   u_sent, failsafe_flew: bool, on_ground: bool = False) -> None:
        """`ran`: the controller's feedback ran this cycle on `estimate` (a
        `StateEstimate` read at `read_s`, loop clock) and `u_sent` went out at `sent_s`;
        `failsafe_flew`: a command not of the controller went out instead; `on_ground`:
        the estimate is on or just above the floor (a takeoff's start, a landing's end),
        where the ground's force, which the model has not, is in the sample."""
        if controller.estimator is None:
            return
        if failsafe_flew or on_ground:
            controller.estimation_gap()
            if failsafe_flew:
                self.paused_cycles += 1
            else:
                self.ground_cycles += 1
            return
        if not ran or u_sent is None:
            return
        offset = read_s - estimate.time_s
        self._offsets.append(offset)
        age_at_read = self.latency_s + max(0.0, offset - min(self._offsets))
        effective = estimate.time_s + age_at_read + max(0.0, sent_s - read_s)
        controller.observed(estimate.time_s, np.asarray(u_sent, dtype=float), effective)
