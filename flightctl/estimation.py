"""Online estimation of the uncertain parameters p = (gx, gy, gz, m_p) (issue 13).

An extended Kalman filter on p as a random walk, driven by the one-step prediction error of
the state estimates and the commands actually sent:

    nu_k = x_{k+1} - f(x_k, u_k, p_hat),   M_k = df/dp (x_k, u_k, p_hat),

with f the controller's own discrete model (RK4 over one control period), so the estimator
and the prediction can never disagree about the dynamics. The measurement noise R is
diagonal (`innovation_std`), which makes the update a 4 x 4 information-form step:

    P+ = (P^-1 + M' R^-1 M)^-1,   p_hat+ = p_hat + P+ M' R^-1 nu.

Why this design and not recursive or moving-horizon least squares: see
docs/results/estimation/ (accuracy, consistency and cost of the three, same data).

Three things beyond the textbook filter:

* **Physical set.** The estimate is projected onto m_p in `payload_mass_range_kg` and
  |g_i| <= `com_bound_m` in the metric of P^-1 (the constrained estimate of Simon & Chia
  2002): clipped coordinates are fixed at the bound and the free ones take the Gaussian
  conditional mean given them, repeated until no coordinate violates its bound.
* **Payload change.** A generalised likelihood ratio test for a jump of p within the last
  `jump_window` cycles: with g_k = M' S^-1 nu and I_k = M' S^-1 M (S the innovation
  covariance), T = (sum g)' (sum I)^-1 (sum g) is chi^2 with 4 dof while the filter's model
  holds. Above the (1 - `jump_false_alarm`) quantile the covariance re-opens to the prior,
  so the estimate re-converges in a few cycles instead of at the random-walk rate.
  Both sums come for free: g_k = P^-1 (p_hat+ - p_hat), I_k = P^-1 P+ M' R^-1 M.
* **Tube weight.** `param_weight()` is W = c P, c the `confidence` quantile of chi^2(4),
  with its axes capped at the prior ellipsoid's: in the frame where the prior W_0 =
  diag(Delta p_max^2) is the unit ball, the eigenvalues of c P above 1 become 1. So W <= W_0
  and W <= c P (Loewner order): the first cycles (P = P_0 >= W_0 / c) are today's ST-MPC,
  and once no axis is capped the ellipsoid contains p with probability `confidence`.

Identifiability (tests/test_estimation.py shows it with the Fisher information): at a
level hover gx, gy act through the gravity torque and m_p through the vertical
acceleration, but df/dgz = 0 exactly. gz stays invisible at any attitude held with w = 0
(thrust and gravity both act along the body z axis through the CoM), under a pure yaw
rotation (w parallel to g_C) and under a vertical acceleration: it shows only in roll and
pitch rates or angular accelerations, i.e. while the attitude changes, as at the corners
of a trajectory.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.stats import chi2

from flightctl import codegen
from flightctl.config import ConfigError, EstimationConfig, VehicleConfig
from flightctl.model import NP, NX, QUAT, continuous_dynamics, rk4

BLOCKS = (slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13))  # r, v, q, w
MAX_HALVINGS = 4      # step halvings per Gauss-Newton iteration before giving up
STEP_TOL_STD = 1e-2   # a Gauss-Newton step below this many posterior std has converged
RIDGE = 1e-9          # relative ridge of the jump test's Fisher information


def param_step(vehicle: VehicleConfig, period_s: float) -> ca.Function:
    """(x, u, p) -> (f(x, u, p), df/dp): the controller's RK4 model over one period."""
    step = rk4(continuous_dynamics(vehicle), period_s, 1, "F")
    x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", 4), ca.SX.sym("p", NP)
    xn = step(x, u, p)
    return ca.Function("param_step", [x, u, p], [xn, ca.densify(ca.jacobian(xn, p))],
                       ["x", "u", "p"], ["x_next", "M"])


@functools.lru_cache(maxsize=8)
def _compiled_step(vehicle: VehicleConfig, period_s: float) -> ca.Function:
    return codegen.compile_functions([param_step(vehicle, period_s)],
                                     f"estimator_{vehicle.name}",
                                     f"the {vehicle.name} estimator model")["param_step"]


class OneStepModel:
    """f(x, u, p) and M = df/dp at one sample, through the compiled model (no conversions)."""

    def __init__(self, vehicle: VehicleConfig, period_s: float):
        self.call = codegen.BufferedCall(_compiled_step(vehicle, period_s))
        self.x_in, self.u_in, self.p_in = (a[0] for a in self.call.inputs)
        self.x_next = self.call.outputs[0][0]
        self.M = self.call.outputs[1].T           # (13, 4) view of the column-major output

    def __call__(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> None:
        self.x_in[:] = x
        self.u_in[:] = u
        self.p_in[:] = p
        self.call()


def innovation(x_next: np.ndarray, x_pred: np.ndarray) -> np.ndarray:
    """x_next - x_pred with x_next's quaternion in x_pred's hemisphere (q ~ -q)."""
    nu = x_next - x_pred
    if np.dot(x_next[QUAT], x_pred[QUAT]) < 0:
        nu[QUAT] = -x_next[QUAT] - x_pred[QUAT]
    return nu


@dataclass
class EstimatorUpdate:
    """What one update found: the innovation, the test statistic, whether it fired."""

    innovation: np.ndarray   # (13,)
    jump_statistic: float
    jump_detected: bool


class ParameterEstimator:
    """EKF on p (random walk) from consecutive state estimates and the commands sent.

    `update(x_k, u_k, x_{k+1})` once per cycle (off the feedback path); `p_hat` (4,),
    `covariance` (4, 4), `param_weight()` (4, 4) for the tubes.
    """

    def __init__(self, vehicle: VehicleConfig, period_s: float, deviation_max,
                 config: EstimationConfig):
        self.config = config
        self.period_s = period_s
        self.p_nominal = np.array(vehicle.nominal_params, dtype=float)
        delta = np.asarray(deviation_max, dtype=float)
        if np.any(delta <= 0):
            raise ConfigError(f"param_deviation_max: estimation needs every Delta p_max > 0 "
                              f"(m, m, m, kg), got {delta.tolist()}")
        self.lower = np.array([*(-np.asarray(config.com_bound_m)),
                               config.payload_mass_range_kg[0]])
        self.upper = np.array([*config.com_bound_m, config.payload_mass_range_kg[1]])
        if np.any(self.p_nominal < self.lower) or np.any(self.p_nominal > self.upper):
            raise ConfigError(f"estimation: the nominal p {self.p_nominal.tolist()} lies "
                              f"outside com_bound_m / payload_mass_range_kg")
        self.prior_weight = np.diag(delta**2)                # W_0 of (12)
        self._prior_sqrt, self._prior_isqrt = np.diag(delta), np.diag(1 / delta)
        self.prior_covariance = np.diag((config.prior_std_factor * delta) ** 2)
        self.process_noise = np.diag(np.square(config.random_walk)) * period_s
        std = np.concatenate([np.full(BLOCKS[i].stop - BLOCKS[i].start, s)
                              for i, s in enumerate(config.innovation_std)])
        self.inv_noise = 1.0 / std**2                       # R^-1 diagonal (13,)
        self.confidence_scale = float(chi2.ppf(config.confidence, NP))
        self.jump_threshold = float(chi2.isf(config.jump_false_alarm, NP))
        self.model = OneStepModel(vehicle, period_s)
        self.reset()

    def reset(self, p_hat: np.ndarray | None = None) -> None:
        """Back to the prior (centred at `p_hat`, default the nominal p_c)."""
        self.p_hat = self.p_nominal.copy() if p_hat is None else np.asarray(p_hat, float).copy()
        self.covariance = self.prior_covariance.copy()
        self._information = np.linalg.inv(self.covariance)
        self.jumps = 0
        self._reset_test()

    def _reset_test(self) -> None:
        W = self.config.jump_window
        self._scores, self._infos = np.zeros((W, NP)), np.zeros((W, NP, NP))
        self._score_sum, self._info_sum = np.zeros(NP), np.zeros((NP, NP))
        self._slot = 0

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    def update(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray) -> EstimatorUpdate:
        """One EKF step from the state estimate x (13,), the command u (4,) sent for the
        following period and the next state estimate x_next (13,)."""
        P = self.covariance + self.process_noise             # random walk over the period
        info_prior = np.linalg.inv(P)
        p_prior = self.p_hat
        p_i, nu, M, cost = self._evaluate(x, u, x_next, p_prior, p_prior, info_prior)
        innovation_prior = nu
        for iteration in range(self.config.iterations):
            # Iterated EKF: Gauss-Newton on the MAP cost of prior + this sample, each step
            # halved until the cost decreases. A single linearisation at p_c misreads the
            # nonlinear CoM terms (the inertia about the CoM changes by m |g_C|^2).
            MtRi = M.T * self.inv_noise                        # M' R^-1 (4, 13)
            J = MtRi @ M
            P_new = np.linalg.inv(info_prior + J)
            delta = p_prior + P_new @ (MtRi @ (nu + M @ (p_i - p_prior))) - p_i
            small = np.all(np.abs(delta) <= STEP_TOL_STD * np.sqrt(np.diag(P_new)))
            if small or iteration == self.config.iterations - 1:
                p_i = p_i + delta          # negligible against the uncertainty: no check
                break
            for _halving in range(MAX_HALVINGS):
                trial = self._evaluate(x, u, x_next, p_i + delta, p_prior, info_prior)
                if trial[3] <= cost:
                    break
                delta = 0.5 * delta
            else:
                break                      # no descent along the step: p_i is the minimum
            p_i, nu, M, cost = trial
        P_new = 0.5 * (P_new + P_new.T)
        step = p_i - p_prior
        # The GLR sums: g = M' S^-1 nu = P^-1 step, I = M' S^-1 M = P^-1 P+ J, kept as
        # running sums over the window (the slot's old term leaves as the new one enters).
        score, info = info_prior @ step, info_prior @ P_new @ J
        info = 0.5 * (info + info.T)
        slot = self._slot
        self._score_sum += score - self._scores[slot]
        self._info_sum += info - self._infos[slot]
        self._scores[slot], self._infos[slot] = score, info
        self._slot = (slot + 1) % len(self._scores)
        g, fisher = self._score_sum, self._info_sum
        # A parameter the window did not excite (gz at hover) has a zero row: the ridge
        # keeps the solve defined without adding evidence.
        ridge = RIDGE * (np.trace(fisher) + 1e-300) * np.eye(NP)
        statistic = float(g @ np.linalg.solve(fisher + ridge, g))
        self.p_hat, self.covariance = self.project(self.p_hat + step, P_new), P_new
        detected = statistic > self.jump_threshold
        if detected:
            # The innovations no longer fit a slowly varying p: forget what was learned
            # about p (not the estimate itself, the best guess there is) and re-converge.
            self.covariance = self.prior_covariance.copy()
            self.jumps += 1
            self._reset_test()
        return EstimatorUpdate(innovation_prior, statistic, detected)

    def _evaluate(self, x, u, x_next, p, p_prior, info_prior):
        """(p, innovation at p, M at p, MAP cost of p): one model call."""
        self.model(x, u, p)
        nu = innovation(x_next, self.model.x_next)
        d = p - p_prior
        cost = float(nu @ (self.inv_noise * nu) + d @ info_prior @ d)
        return p, nu, self.model.M.copy(), cost

    def project(self, p: np.ndarray, P: np.ndarray) -> np.ndarray:
        """The estimate in the physical set: the P^-1-metric projection onto the box,
        fixing violated coordinates at their bound and conditioning the others on them."""
        q, bound = p.copy(), np.zeros(NP)
        fixed = np.zeros(NP, dtype=bool)
        for _ in range(NP):
            out = (q < self.lower) | (q > self.upper)
            if not out.any():
                break
            bound[out] = np.clip(q[out], self.lower[out], self.upper[out])
            fixed |= out
            free = ~fixed
            gain = P[np.ix_(free, fixed)] @ np.linalg.inv(P[np.ix_(fixed, fixed)])
            q[free] = p[free] + gain @ (bound[fixed] - p[fixed])
            q[fixed] = bound[fixed]
        return np.clip(q, self.lower, self.upper)

    def param_weight(self) -> np.ndarray:
        """W (4, 4) for the tubes: c P with its axes capped at the prior ellipsoid's."""
        Y = self._prior_isqrt @ (self.confidence_scale * self.covariance) @ self._prior_isqrt
        lam, V = np.linalg.eigh(0.5 * (Y + Y.T))
        Y = (V * np.minimum(lam, 1.0)) @ V.T
        return self._prior_sqrt @ Y @ self._prior_sqrt

    def param_factor(self) -> np.ndarray:
        """L (4, 4) with L L' = param_weight(): tubes built from M L with unit weights are
        the tubes of the full matrix W (Pi and Theta are linear in M)."""
        W = self.param_weight()
        lam, V = np.linalg.eigh(W)
        return V * np.sqrt(np.maximum(lam, 0.0))


def hover_input(vehicle: VehicleConfig, payload_mass_kg: float) -> float:
    """u_h = m g / (4 k_f) per rotor, in input units, for the payload `payload_mass_kg`."""
    mass = vehicle.mass_robot_kg + payload_mass_kg
    return mass * vehicle.gravity_m_s2 / (4 * vehicle.thrust_coefficient
                                         * vehicle.input_scale_rad2_s2)


def make_estimator(vehicle: VehicleConfig, period_s: float, deviation_max,
                   config: EstimationConfig) -> ParameterEstimator | None:
    """The estimator that `config` asks for, or None when estimation is off."""
    if not config.enabled:
        return None
    return ParameterEstimator(vehicle, period_s, deviation_max, config)
