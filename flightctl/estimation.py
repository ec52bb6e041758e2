"""Online estimation of the uncertain parameters p = (gx, gy, gz, m_p) (issue 13).

An extended Kalman filter on p as a random walk, driven by the one-step prediction error of
the state estimates and the commands actually sent:

    nu_k = x_{k+1} - f(x_k, u_k, p_hat),   M_k = df/dp (x_k, u_k, p_hat),

with f the controller's own discrete model (RK4 over one control period), so the estimator
and the prediction can never disagree about the dynamics. The measurement noise R is
diagonal (`innovation_std`; in-process, where the samples are exact, `model_error_std`
with the opt-in `exact_sample_noise: model_error_std`), which makes the update a 4 x 4
information-form step:

    P+ = (P^-1 + M' R^-1 M)^-1,   p_hat+ = p_hat + P+ M' R^-1 nu.

It is iterated (Gauss-Newton on the MAP cost of prior + sample, steps halved until the
cost decreases; usually 1-2 model calls a cycle). Why this design and not the plain EKF,
recursive least squares with forgetting or moving-horizon least squares: see
docs/results/estimation/compare.py (accuracy, NEES consistency and cost, same data). The
whole update is one call of generated C (`ekf_update`: the model calls of the iteration
are conditional, so only the steps taken run): 0.05-0.09 ms a cycle in flight.

This filter takes the state estimates as exact, which the in-process sim's are. For
noisy ones (the service's odometry) `make_estimator` builds the joint filter on (x, p)
of `flightctl.joint_estimation` instead, with the same interface.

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
* **Tube weight.** `param_weight()` is W = c P, c the `confidence` quantile of chi^2(4)
  (`tube_quantile: per-row`: of chi^2(1), so that each tightened row, not the ellipsoid,
  holds with probability `confidence`), with its axes capped at the prior ellipsoid's:
  in the frame where the prior W_0 = diag(Delta p_max^2) is the unit ball, the eigenvalues
  of c P above 1 become 1. So W <= W_0 and W <= c P (Loewner order): the first cycles
  (P = P_0 >= W_0 / c) are today's ST-MPC, and once no axis is capped the ellipsoid
  contains p with probability `confidence` (per-row: each row's tightening does).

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
from flightctl.model import NP, NX, QUAT, continuous_dynamics

BLOCKS = (slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13))  # r, v, q, w
OUTLIER_RUN = 3         # consecutive innovation-gate outliers that count as a change of p
ODOMETRY_NOISE_GAIN = 1.0
"""Innovation variance per unit variance of the state estimates' noise. The innovation's
noise n_{k+1} - A n_k has twice the variance, but consecutive innovations share n_{k+1}
with opposite signs (correlation about -1/2), so it averages out faster than white noise
of that variance. In closed loop (docs/results/estimation/noise_consistency.py, 20 flights)
the mean NEES was 2.23 with 1 and 1.29 with 2, against the band [2.86, 5.33]: no gain
makes this filter consistent (gx, gy cautious, gz and m_p overconfident), which is why
noisy state estimates get the joint filter (`flightctl.joint_estimation`)."""
MAX_HALVINGS = 4      # step halvings per Gauss-Newton iteration before giving up
STEP_TOL_STD = 1e-2   # a Gauss-Newton step below this many posterior std has converged
RIDGE = 1e-9          # relative ridge of the jump test's Fisher information


def sensitivity_stage(vehicle: VehicleConfig) -> ca.Function:
    """(x, u, p, X) -> (f_c(x, u, p), df_c/dx X + df_c/dp): one RK4 stage carrying the
    forward sensitivity X = dx/dp (13 x 4). An RK4 step and its Jacobian call this one
    function four times instead of inlining four copies of it: a quarter of the machine
    code, and in flight, where each update finds its code evicted by the controller's
    linearisation and QP, the update's cost is mostly fetching its code."""
    f_c = continuous_dynamics(vehicle)
    x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", 4), ca.SX.sym("p", NP)
    X = ca.SX.sym("X", NX, NP)
    f = f_c(x, u, p)
    return ca.Function("sens_stage", [x, u, p, X],
                       [f, ca.jtimes(f, ca.vertcat(x, p), ca.vertcat(X, ca.SX.eye(NP)))],
                       ["x", "u", "p", "X"], ["f", "dfdp"])


def _rk4_sensitivity(stage: ca.Function, x, u, p, h, X=None):
    """One RK4 step of length h with u held and its sensitivity, (x+, dx+/dp), from x and
    X = dx/dp (None: x does not depend on p), as `flightctl.model.rk4`."""
    X0 = ca.MX.zeros(NX, NP) if X is None else X
    k1, d1 = stage(x, u, p, X0)
    k2, d2 = stage(x + h / 2 * k1, u, p, X0 + h / 2 * d1)
    k3, d3 = stage(x + h / 2 * k2, u, p, X0 + h / 2 * d2)
    k4, d4 = stage(x + h * k3, u, p, X0 + h * d3)
    return (x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4),
            X0 + h / 6 * (d1 + 2 * d2 + 2 * d3 + d4))


def param_step(vehicle: VehicleConfig, period_s: float) -> ca.Function:
    """(x, u, p) -> (f(x, u, p), df/dp): the controller's RK4 model over one period."""
    x, u, p = ca.MX.sym("x", NX), ca.MX.sym("u", 4), ca.MX.sym("p", NP)
    xn, M = _rk4_sensitivity(sensitivity_stage(vehicle), x, u, p, period_s)
    return ca.Function("param_step", [x, u, p], [xn, M], ["x", "u", "p"], ["x_next", "M"])


def _spd_inverse(H):
    """Inverse of a small symmetric positive definite SX matrix through its Cholesky
    factor, unrolled (stable where the cofactor formula is not: P spans 1e-8..1e-2)."""
    n = H.shape[0]
    L = [[0.0] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = ca.sqrt(H[j, j] - sum(L[j][k] ** 2 for k in range(j)))
        for i in range(j + 1, n):
            L[i][j] = (H[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    Li = [[0.0] * n for _ in range(n)]
    for i in range(n):
        Li[i][i] = 1 / L[i][i]
        for j in range(i):
            Li[i][j] = -sum(L[i][k] * Li[k][j] for k in range(j, i)) / L[i][i]
    Li = ca.vertcat(*[ca.horzcat(*row) for row in Li])
    return ca.mtimes(Li.T, Li)


def _map_step() -> ca.Function:
    """The Gauss-Newton step of the MAP cost from the prediction and its sensitivity:
    (pred, M, x+, p_i, p0, P, R^-1) -> (delta, P+, cost at p_i, J = M'R^-1M, P^-1, nu)."""
    pred, M, xn = ca.SX.sym("pred", NX), ca.SX.sym("M", NX, NP), ca.SX.sym("x_next", NX)
    p_i, p0, rinv = ca.SX.sym("p_i", NP), ca.SX.sym("p0", NP), ca.SX.sym("rinv", NX)
    P = ca.SX.sym("P", NP, NP)
    sign = ca.if_else(ca.dot(xn[QUAT], pred[QUAT]) < 0, -1, 1)
    nu = ca.vertcat(xn[0:6] - pred[0:6], sign * xn[QUAT] - pred[QUAT], xn[10:13] - pred[10:13])
    info_prior = _spd_inverse(0.5 * (P + P.T))
    MtRi = ca.mtimes(M.T, ca.diag(rinv))
    J = ca.mtimes(MtRi, M)
    P_new = _spd_inverse(info_prior + J)
    d = p_i - p0
    delta = p0 + ca.mtimes(P_new, ca.mtimes(MtRi, nu + ca.mtimes(M, d))) - p_i
    cost = ca.dot(nu, rinv * nu) + ca.dot(d, ca.mtimes(info_prior, d))
    return ca.Function("map_step", [pred, M, xn, p_i, p0, P, rinv],
                       [delta, P_new, cost, J, info_prior, nu],
                       ["pred", "M", "x_next", "p_i", "p0", "P", "rinv"],
                       ["delta", "P_new", "cost", "J", "P_inv", "nu"])


def gauss_newton_step(vehicle: VehicleConfig, switched: bool = False) -> ca.Function:
    """One Gauss-Newton step of the MAP cost |x+ - f(x, u, p)|^2_R^-1 + |p - p0|^2_P^-1
    at p_i: (x, u, x+, p_i, p0, P, R^-1 diagonal, h) -> (delta, P+, cost at p_i, J =
    M'R^-1M, P^-1, innovation at p_i), with x+'s quaternion aligned to the prediction's.

    f is one RK4 step of length h with u held. `switched`: three inputs more, u_prev,
    h_prev and timing_var: u_prev is held for h_prev, then u for h (the command sent after
    x was measured took effect h_prev into the interval: latency; `CommandTimeline`), the
    switch time known to a variance timing_var (s^2)."""
    stage, f_c = sensitivity_stage(vehicle), continuous_dynamics(vehicle)
    x, u, xn = ca.MX.sym("x", NX), ca.MX.sym("u", 4), ca.MX.sym("x_next", NX)
    p_i, p0, rinv = ca.MX.sym("p_i", NP), ca.MX.sym("p0", NP), ca.MX.sym("rinv", NX)
    P, h = ca.MX.sym("P", NP, NP), ca.MX.sym("h")
    inputs = [x, u, xn, p_i, p0, P, rinv, h]
    start, X = x, None
    if switched:
        u_prev, h_prev = ca.MX.sym("u_prev", 4), ca.MX.sym("h_prev")
        timing_var = ca.MX.sym("timing_var")
        start, X = _rk4_sensitivity(stage, x, u_prev, p_i, h_prev)
        inputs += [u_prev, h_prev, timing_var]
        # An error dt in the switch time moves x+ by about (f(u_prev) - f(u)) dt: its
        # variance joins R per component (the jitter of when the vehicle applied u)
        jump = f_c(start, u_prev, p_i) - f_c(start, u, p_i)
        rinv = 1 / (1 / rinv + timing_var * jump**2)
    pred, M = _rk4_sensitivity(stage, start, u, p_i, h, X)
    outputs = _map_step()(pred, M, xn, p_i, p0, P, rinv)
    return ca.Function("gn_step2" if switched else "gn_step", inputs, list(outputs),
                       [str(s.name()) for s in inputs],
                       ["delta", "P_new", "cost", "J", "P_inv", "nu"])


def glr_statistic() -> ca.Function:
    """(g, I) -> g' (I + ridge)^-1 g, the ridge RIDGE * trace(I) keeping I invertible."""
    g, info = ca.SX.sym("g", NP), ca.SX.sym("I", NP, NP)
    sym = 0.5 * (info + info.T)
    ridge = RIDGE * (ca.trace(sym) + 1e-300) * ca.SX.eye(NP)
    return ca.Function("glr", [g, info], [ca.dot(g, ca.mtimes(_spd_inverse(sym + ridge), g))],
                       ["g", "I"], ["statistic"])


JACOBI_SWEEPS = 6   # cyclic Jacobi sweeps of a 4 x 4 symmetric matrix: to round-off


def _jacobi_rotation(p: int, q: int) -> ca.Function:
    """(A, V) -> (J' A J, V J): the Jacobi rotation zeroing A[p, q] (symmetric A)."""
    A, V = ca.SX.sym("A", NP, NP), ca.SX.sym("V", NP, NP)
    apq, app, aqq = A[p, q], A[p, p], A[q, q]
    zero = apq == 0
    tau = (aqq - app) / (2 * ca.if_else(zero, 1, apq))
    t = ca.if_else(tau >= 0, 1, -1) / (ca.fabs(tau) + ca.sqrt(1 + tau**2))
    t = ca.if_else(zero, 0, t)
    cs = 1 / ca.sqrt(1 + t**2)
    sn = t * cs
    J = ca.SX.eye(NP)
    J[p, p], J[q, q], J[p, q], J[q, p] = cs, cs, sn, -sn
    return ca.Function(f"jacobi_{p}{q}", [A, V], [ca.mtimes(ca.mtimes(J.T, A), J),
                                                  ca.mtimes(V, J)])


def capped_factor() -> ca.Function:
    """(P, delta, c) -> L with L L' = W, W = c P with its axes capped at the prior
    ellipsoid's: Y = c S^-1 P S^-1 (S = diag(delta), the prior W_0 = S^2 the unit ball),
    Y = V diag(lam) V' by cyclic Jacobi rotations, L = S V diag(sqrt(min(max(lam, 0), 1))).
    Generated C, like the model: one call instead of a LAPACK call and its numpy glue
    (each rotation one small function called every sweep, not 36 inlined copies)."""
    P, delta, c = ca.MX.sym("P", NP, NP), ca.MX.sym("delta", NP), ca.MX.sym("c")
    A = c * ca.mtimes(ca.mtimes(ca.diag(1 / delta), 0.5 * (P + P.T)), ca.diag(1 / delta))
    V = ca.MX.eye(NP)
    rotations = [_jacobi_rotation(p, q) for p in range(NP - 1) for q in range(p + 1, NP)]
    for _sweep in range(JACOBI_SWEEPS):
        for rotation in rotations:
            A, V = rotation(A, V)
    lam = ca.diag(A)
    L = ca.mtimes(ca.diag(delta), ca.mtimes(V, ca.diag(ca.sqrt(ca.fmin(ca.fmax(lam, 0), 1)))))
    return ca.Function("capped_factor", [P, delta, c], [L], ["P", "delta", "c"], ["L"])


def projection() -> ca.Function:
    """(p, P, lower, upper) -> the P^-1-metric projection of p onto the box, as
    `ParameterEstimator.project` (its reference): violated coordinates are fixed at their
    bound and the free ones conditioned on them, NP passes. The conditioning on a varying
    subset F is one inverse of the masked D P D + (I - D) (D = diag of F's indicator),
    whose F-block is P_FF^-1 and whose rest is the identity."""
    p, P = ca.SX.sym("p", NP), ca.SX.sym("P", NP, NP)
    lower, upper = ca.SX.sym("lower", NP), ca.SX.sym("upper", NP)
    q, bound, fixed = p, ca.SX.zeros(NP), ca.SX.zeros(NP)
    for _ in range(NP):
        out = ca.logic_or(q < lower, q > upper)
        bound = ca.if_else(out, ca.fmin(ca.fmax(q, lower), upper), bound)
        fixed = ca.logic_or(fixed, out)
        D, F = ca.diag(fixed), ca.diag(1 - fixed)
        conditional = ca.mtimes(ca.mtimes(ca.mtimes(F, P), D),
                                ca.mtimes(_spd_inverse(ca.mtimes(ca.mtimes(D, P), D) + F),
                                          ca.mtimes(D, bound - p)))
        moved = ca.if_else(fixed, bound, p + conditional)
        q = ca.if_else(ca.sum1(out) > 0, moved, q)
    return ca.Function("projection", [p, P, lower, upper],
                       [ca.fmin(ca.fmax(q, lower), upper)], ["p", "P", "lower", "upper"], ["q"])


def state_size(window: int) -> int:
    """Length of `ekf_update`'s state: p_hat, P, the jump test's sums and its window."""
    return (NP + NP * NP) * (2 + window)


def _unpack_state(state, window: int):
    """(p_hat, P, score_sum, info_sum, scores (NP x W), infos (NP^2 x W)) of the state
    vector (matrices column-major; the oldest sample of the window first)."""
    n, m = NP, NP * NP
    at = np.cumsum([0, n, m, n, m, n * window, m * window])
    return (state[at[0]:at[1]], ca.reshape(state[at[1]:at[2]], n, n), state[at[2]:at[3]],
            ca.reshape(state[at[3]:at[4]], n, n), ca.reshape(state[at[4]:at[5]], n, window),
            ca.reshape(state[at[5]:at[6]], m, window))


def ekf_update(vehicle: VehicleConfig, iterations: int, window: int,
               switched: bool = False) -> ca.Function:
    """One whole update of `ParameterEstimator` as one function: the iterated Gauss-Newton
    steps with step halving (each model evaluation a conditional call, so only the steps
    taken run), the jump test's window and statistic, the projection onto the physical
    set, the covariance re-opened on a detected change, and the tube factor of the result.

    (x, u, x_next, h, [u_prev, h_prev, timing_var,] interval, state, rinv, walk_rate,
    lower, upper, prior, delta_max, c, threshold) -> (state_next, gate = nu' S^-1 nu at
    the prior, nu at the prior, jump statistic, detected, L, P of the random walk)."""
    gn = gauss_newton_step(vehicle, switched)
    at_p = gn.name_in().index("p_i")
    sample = [ca.MX.sym(gn.name_in(i), gn.sparsity_in(i)) for i in range(gn.n_in())
              if i != at_p]

    def model_at(p_i, args):
        return gn(*args[:at_p], p_i, *args[at_p:])

    def syms(*shapes):
        return [ca.MX.sym(f"s{i}", *shape) for i, shape in enumerate(shapes)]

    vec, mat = (NP, 1), (NP, NP)
    # a halving trial: (found, d, candidate delta, P+, J, cost; p_i, cost at p_i; sample)
    trial_in = syms((1, 1), vec, vec, mat, mat, (1, 1), vec, (1, 1)) + sample
    found, d, _, _, _, _, p_i, cost = trial_in[:8]
    c_delta, c_P, c_cost, c_J, _, _ = model_at(p_i + d, sample)
    ok = c_cost <= cost
    trial = ca.Function("gn_trial", trial_in, [ok, ca.if_else(ok, d, 0.5 * d), c_delta, c_P,
                                               c_J, c_cost])
    keep = ca.Function("gn_trial_keep", trial_in, trial_in[:6])
    trial_if = ca.Function.if_else("gn_trial_if", keep, trial)
    # the step search of one iteration: (p_i, delta, cost, P+, J; sample) -> (p_i, delta,
    # cost, P+, J, done); halving until the cost decreases, done when it never does
    search_in = syms(vec, vec, (1, 1), mat, mat) + sample
    p_i, delta, cost, P_new, J = search_in[:5]
    T = [ca.MX(0), delta, delta, P_new, J, cost]
    for _halving in range(MAX_HALVINGS):
        T = trial_if(T[0], *T, p_i, cost, *sample)
    found = T[0]
    search = ca.Function("gn_search", search_in, [
        ca.if_else(found, p_i + T[1], p_i), ca.if_else(found, T[2], delta),
        ca.if_else(found, T[5], cost), ca.if_else(found, T[3], P_new),
        ca.if_else(found, T[4], J), ca.logic_not(found)])
    finish = ca.Function("gn_finish", search_in, [p_i + delta, delta, cost, P_new, J,
                                                  ca.MX(1)])
    advance = ca.Function.if_else("gn_advance", finish, search)
    # one iteration, skipped once done: (p_i, delta, cost, P+, J, done, stop; sample)
    iter_in = syms(vec, vec, (1, 1), mat, mat, (1, 1), (1, 1)) + sample
    p_i, delta, cost, P_new, J, done, stop = iter_in[:7]
    iteration = ca.Function("gn_iteration", iter_in,
                            advance(stop, p_i, delta, cost, P_new, J, *sample))
    hold = ca.Function("gn_hold", iter_in, iter_in[:6])
    iteration_if = ca.Function.if_else("gn_iteration_if", hold, iteration)

    # the update itself
    h, interval = ca.MX.sym("h"), ca.MX.sym("interval")
    state = ca.MX.sym("state", state_size(window))
    rinv, walk_rate = ca.MX.sym("rinv", NX), ca.MX.sym("walk_rate", NP)
    lower, upper = ca.MX.sym("lower", NP), ca.MX.sym("upper", NP)
    prior, delta_max = ca.MX.sym("prior", NP, NP), ca.MX.sym("delta_max", NP)
    c, threshold = ca.MX.sym("c"), ca.MX.sym("threshold")
    p0, cov, score_sum, info_sum, scores, infos = _unpack_state(state, window)
    P_walk = cov + ca.diag(walk_rate * interval)          # random walk over the interval
    given = {s.name(): s for s in sample}
    given.update(h=h, p0=p0, P=P_walk, rinv=rinv)
    args = [given[s.name()] for s in sample]
    delta, P_new, cost, J, P_inv, nu = model_at(p0, args)
    gate = cost - ca.dot(delta, ca.mtimes(P_inv + J, delta))   # nu' S^-1 nu (Woodbury)
    p_i, done = p0, ca.MX(0)
    for it in range(iterations):
        small = ca.mmin(ca.fabs(delta) <= STEP_TOL_STD * ca.sqrt(ca.diag(P_new)))
        stop = ca.MX(1) if it == iterations - 1 else small
        p_i, delta, cost, P_new, J, done = iteration_if(done, p_i, delta, cost, P_new, J,
                                                        done, stop, *args)
    step = p_i - p0
    score, info = ca.mtimes(P_inv, step), ca.mtimes(ca.mtimes(P_inv, P_new), J)
    score_sum = score_sum + (score - scores[:, 0])
    info_sum = info_sum + (info - ca.reshape(infos[:, 0], NP, NP))
    statistic = glr_statistic()(score_sum, info_sum)
    p_next = projection()(p0 + step, P_new, lower, upper)
    detected = statistic > threshold
    cov_next = ca.if_else(detected, prior, P_new)
    tail = ca.vertcat(score_sum, ca.vec(info_sum), ca.vec(ca.horzcat(scores[:, 1:], score)),
                      ca.vec(ca.horzcat(infos[:, 1:], ca.vec(info))))
    state_next = ca.vertcat(p_next, ca.vec(cov_next), ca.if_else(detected, 0 * tail, tail))
    L = capped_factor()(cov_next, delta_max, c)
    names = (["x", "u", "x_next", "h"] + (["u_prev", "h_prev", "timing_var"] if switched
                                           else []) + ["interval", "state", "rinv",
                                                       "walk_rate", "lower", "upper",
                                                       "prior", "delta_max", "c",
                                                       "threshold"])
    inputs = [given[n] if n in given else {"interval": interval, "state": state,
                                           "walk_rate": walk_rate, "lower": lower,
                                           "upper": upper, "prior": prior,
                                           "delta_max": delta_max, "c": c,
                                           "threshold": threshold}[n] for n in names]
    return ca.Function("ekf_update2" if switched else "ekf_update", inputs,
                       [state_next, gate, nu, statistic, detected, L, P_walk], names,
                       ["state_next", "gate", "nu", "statistic", "detected", "L", "P_walk"])


@functools.lru_cache(maxsize=8)
def _compiled(vehicle: VehicleConfig, period_s: float, iterations: int = 8,
              window: int = 10) -> dict[str, ca.Function]:
    return codegen.compile_functions([param_step(vehicle, period_s),
                                      ekf_update(vehicle, iterations, window),
                                      ekf_update(vehicle, iterations, window, switched=True),
                                      capped_factor()],
                                     f"estimator_{vehicle.name}",
                                     f"the {vehicle.name} estimator model")


class OneStepModel:
    """f(x, u, p) and M = df/dp at one sample, through the compiled model (no conversions)."""

    def __init__(self, vehicle: VehicleConfig, period_s: float):
        self.call = codegen.BufferedCall(_compiled(vehicle, period_s)["param_step"])
        self.x_in, self.u_in, self.p_in = (a[0] for a in self.call.inputs)
        self.x_next = self.call.outputs[0][0]
        self.M = self.call.outputs[1].T           # (13, 4) view of the column-major output

    def __call__(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> None:
        self.x_in[:] = x
        self.u_in[:] = u
        self.p_in[:] = p
        self.call()


class _Buffers:
    """A compiled function's inputs and outputs as named flat numpy views (square matrix
    outputs are symmetric here, so CasADi's column-major order does not matter)."""

    def __init__(self, function: ca.Function, **bound: np.ndarray):
        self._call = codegen.BufferedCall(function)
        for name, array in bound.items():
            self._call.bind_input(function.index_in(name), array)
        for i in range(function.n_in()):
            arr = self._call.inputs[i]
            setattr(self, function.name_in(i), arr.reshape(-1) if arr.shape[0] == 1 else arr)
        for i in range(function.n_out()):
            arr = self._call.outputs[i]
            setattr(self, function.name_out(i), arr.reshape(-1) if arr.shape[0] == 1 else arr)

    def __call__(self) -> None:
        self._call()


def _per_component(block_values) -> np.ndarray:
    """(13,) from one value per block (r, v, q, w)."""
    return np.concatenate([np.full(b.stop - b.start, float(v))
                           for b, v in zip(BLOCKS, block_values, strict=True)])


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
                 config: EstimationConfig, odometry_noise_std=None,
                 command_timing_std_s: float = 0.0, outlier_probability: float = 0.0,
                 exact_samples: bool = False):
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
        self.prior_covariance = np.diag((config.prior_std_factor * delta) ** 2)
        self.random_walk_rate = np.diag(np.square(config.random_walk))   # per second
        self.process_noise = self.random_walk_rate * period_s
        # R: `innovation_std`, or with exact samples (the in-process loops) and
        # `exact_sample_noise: model_error_std` the model's own one-step error
        self.exact_samples = exact_samples
        std = _per_component(config.model_error_std
                             if exact_samples and config.exact_sample_noise == "model_error_std"
                             else config.innovation_std)
        # The state estimates' own noise n (std per block of r, v, q, w) enters the
        # innovation x_{k+1} + n_{k+1} - f(x_k + n_k) as n_{k+1} - A n_k: R gains
        # ODOMETRY_NOISE_GAIN * var(n) (see there).
        self.odometry_noise_std = (np.zeros(4) if odometry_noise_std is None
                                   else np.asarray(odometry_noise_std, dtype=float))
        if self.odometry_noise_std.shape != (4,) or np.any(self.odometry_noise_std < 0):
            raise ConfigError(f"estimate.noise_std: expected 4 values >= 0 (m, m/s, 1, "
                              f"rad/s), got {self.odometry_noise_std.tolist()}")
        var = std**2 + ODOMETRY_NOISE_GAIN * _per_component(self.odometry_noise_std) ** 2
        self.inv_noise = 1.0 / var                          # R^-1 diagonal (13,)
        # c of W = c P: the `confidence` quantile of chi^2(4) (the ellipsoid holds p) or of
        # chi^2(1) (`tube_quantile: per-row`: each row's rho = sqrt(c theta' P theta) is
        # the `confidence` quantile of |theta' (p - p_hat)| under N(p_hat, P))
        dof = NP if config.tube_quantile == "ellipsoid" else 1
        self.confidence_scale = float(chi2.ppf(config.confidence, dof))
        self.jump_threshold = float(chi2.isf(config.jump_false_alarm, NP))
        if np.any(self.odometry_noise_std > 0):
            # White odometry noise gives each innovation about twice the variance R
            # assumes (see ODOMETRY_NOISE_GAIN): the estimate, over many samples, does not
            # see it, but the jump test's few-sample sums do (its statistic's tail was
            # twice chi^2(4)'s in closed loop), so its threshold scales with it
            self.jump_threshold *= 2.0 / ODOMETRY_NOISE_GAIN
        # innovation gate: nu' S^-1 nu above the (1 - outlier_probability) chi^2(13)
        # quantile is an outlier (0: no gate, as in the noise-free sim)
        self.outlier_threshold = (float(chi2.isf(outlier_probability, NX))
                                  if outlier_probability > 0 else None)
        self.outliers = 0
        self._outlier_run = 0
        functions = _compiled(vehicle, period_s, config.iterations, config.jump_window)
        # The whole filter state (p_hat, P, the jump test's window) is one vector that both
        # compiled updates read in place; an update returns the next one.
        self._state = np.zeros(state_size(config.jump_window))
        self._p_view = self._state[:NP]
        self._p_view.flags.writeable = False
        self._cov_view = self._state[NP:NP + NP * NP].reshape(NP, NP)   # symmetric
        self._cov_view.flags.writeable = False
        self._held = _Buffers(functions["ekf_update"], state=self._state)
        self._switched = _Buffers(functions["ekf_update2"], state=self._state)
        for b in (self._held, self._switched):
            b.rinv[:], b.walk_rate[:] = self.inv_noise, np.diag(self.random_walk_rate)
            b.lower[:], b.upper[:], b.prior[:] = self.lower, self.upper, self.prior_covariance
            b.delta_max[:], b.c[0] = delta, self.confidence_scale
        self.jump_threshold = self.jump_threshold            # into both updates
        self._switched.timing_var[0] = command_timing_std_s**2
        self._factor = _Buffers(functions["capped_factor"])
        self._factor.delta[:], self._factor.c[0] = delta, self.confidence_scale
        self._factor_out: np.ndarray | None = None   # the last update's L, while current
        self.reset()

    @property
    def jump_threshold(self) -> float:
        return self._jump_threshold

    @jump_threshold.setter
    def jump_threshold(self, value: float) -> None:
        self._jump_threshold = float(value)
        for b in getattr(self, "_held", None), getattr(self, "_switched", None):
            if b is not None:
                b.threshold[0] = self._jump_threshold

    @property
    def p_hat(self) -> np.ndarray:
        """The estimate (4,): a read-only view of the filter state (copy it to keep it)."""
        return self._p_view

    @property
    def covariance(self) -> np.ndarray:
        """Its covariance (4, 4): a read-only view of the filter state."""
        return self._cov_view

    @covariance.setter
    def covariance(self, P: np.ndarray) -> None:
        self._state[NP:NP + NP * NP] = np.asarray(P, dtype=float).T.reshape(-1)
        self._factor_out = None

    def reset(self, p_hat: np.ndarray | None = None) -> None:
        """Back to the prior (centred at `p_hat`, default the nominal p_c)."""
        self._state[:NP] = self.p_nominal if p_hat is None else np.asarray(p_hat, float)
        self.covariance = self.prior_covariance
        self.jumps = 0
        self._outlier_run = 0
        self._reset_test()

    def _reset_test(self) -> None:
        self._state[NP + NP * NP:] = 0.0

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    def _bound_call(self, interval_s: float | None, u_prev: np.ndarray | None,
                    switch_s: float):
        """The compiled call for this interval (held command, or switched after
        `switch_s`), its interval inputs written."""
        dt = self.period_s if interval_s is None else interval_s
        switched = u_prev is not None and switch_s > 0.0
        b = self._switched if switched else self._held
        if switched:
            b.u_prev[:], b.h_prev[0], b.h[0] = u_prev, switch_s, dt - switch_s
        else:
            b.h[0] = dt
        b.interval[0] = dt
        return b

    def update(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
               interval_s: float | None = None, u_prev: np.ndarray | None = None,
               switch_s: float = 0.0) -> EstimatorUpdate:
        """One EKF step from the state estimate x (13,), the command u (4,) in effect until
        the next state estimate x_next (13,), `interval_s` later (default: one period).
        With `u_prev`, the command before u held for the first `switch_s` of the interval
        (the vehicle received u late: latency). One call of the compiled `ekf_update`."""
        b = self._bound_call(interval_s, u_prev, switch_s)
        b.x[:], b.u[:], b.x_next[:] = x, u, x_next
        b()
        if self.outlier_threshold is not None:
            normalised = float(b.gate[0])
            if normalised > self.outlier_threshold:
                return self._outlier(b.nu.copy(), normalised, b.P_walk)
            self._outlier_run = 0
        self._state[:] = b.state_next
        self._factor_out = b.L
        detected = bool(b.detected[0])
        if detected:
            # The innovations no longer fit a slowly varying p: the update forgot what
            # was learned about p (not the estimate itself, the best guess there is).
            self.jumps += 1
        return EstimatorUpdate(b.nu.copy(), float(b.statistic[0]), detected)

    def _outlier(self, innovation: np.ndarray, normalised: float, P) -> EstimatorUpdate:
        """A sample the filter's model cannot explain (a timing glitch of the link or the
        vehicle) is not learned from; `OUTLIER_RUN` in a row are a change of p instead
        (a payload change makes every sample an outlier until the covariance re-opens)."""
        self.outliers += 1
        self._outlier_run += 1
        self.covariance = P                       # the random walk still happened
        if self._outlier_run < OUTLIER_RUN:
            return EstimatorUpdate(innovation, normalised, False)
        self.covariance = self.prior_covariance
        self.jumps += 1
        self._outlier_run = 0
        self._reset_test()
        return EstimatorUpdate(innovation, normalised, True)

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

    def param_factor(self) -> np.ndarray:
        """L (4, 4) with L L' = W, W = c P with its axes capped at the prior ellipsoid's:
        in the frame where W_0 is the unit ball, eigenvalues of c P above 1 become 1.
        Tubes built from M L with unit weights are the tubes of the full matrix W (Pi and
        Theta are linear in M). After an update, the one that update computed."""
        if self._factor_out is None:
            f = self._factor
            f.P[:] = self.covariance
            f()
            self._factor_out = f.L
        return self._factor_out.T.copy()      # CasADi's column-major (4, 4) output

    def param_weight(self) -> np.ndarray:
        """W (4, 4) for the tubes: W <= W_0 and W <= c P (Loewner order)."""
        L = self.param_factor()
        return L @ L.T


TIME_TOL_S = 1e-9   # two times closer than this are the same instant


@dataclass
class Sample:
    """One estimator sample: x, then `x_next` `interval_s` later, with `u` in effect
    (after `u_prev` for the first `switch_s` of the interval, when u_prev is given)."""

    x: np.ndarray
    u: np.ndarray
    x_next: np.ndarray
    interval_s: float
    u_prev: np.ndarray | None = None
    switch_s: float = 0.0


class CommandTimeline:
    """Which commands were in effect between two consecutive state estimates, on the
    estimates' clock (the vehicle's).

    `command(u, effective_s)` says that u takes effect at `effective_s` (the measurement
    time plus the latency until the vehicle has it); `estimate(x, t_s)` returns the
    `Sample` from the previous estimate to this one, or None where the one-step model
    cannot take the interval: the first estimate, time not advancing, an interval longer
    than `max_interval_s`, no command known at its start, or more than one change of
    command inside it. `reset()` forgets everything (a command it was not told of went
    out, or the controller restarts): the estimate is kept, only the chain of samples
    starts again.
    """

    def __init__(self, max_interval_s: float):
        self.max_interval_s = max_interval_s
        self._commands: list[tuple[float, np.ndarray]] = []   # (effective_s, u), in order
        self._last: tuple[np.ndarray, float] | None = None
        self.skipped = 0          # estimates that could not be paired into a sample

    def reset(self) -> None:
        self._commands.clear()
        self._last = None

    @property
    def has_estimate(self) -> bool:
        """An estimate is known that the next one would pair with."""
        return self._last is not None

    def command(self, u: np.ndarray, effective_s: float) -> None:
        self._commands.append((effective_s, np.array(u, dtype=float)))
        if len(self._commands) > 8:            # far more than one interval needs
            del self._commands[0]

    def estimate(self, x: np.ndarray, t_s: float) -> Sample | None:
        last, self._last = self._last, (np.array(x, dtype=float), t_s)
        if last is None:
            return None
        x0, t0 = last
        interval = t_s - t0
        at_start, changes = None, []
        for effective, u in self._commands:
            if effective <= t0 + TIME_TOL_S:
                at_start = u
            elif effective < t_s - TIME_TOL_S:
                changes.append((effective, u))
        if (not TIME_TOL_S < interval <= self.max_interval_s or at_start is None
                or len(changes) > 1):
            self.skipped += 1
            return None
        if not changes:
            return Sample(x0, at_start, self._last[0], interval)
        effective, u = changes[0]
        return Sample(x0, u, self._last[0], interval, at_start, effective - t0)


def learned_fraction(P, M, inv_noise, process_noise) -> np.ndarray:
    """I - Phi_j (N, 4, 4), j = 0..N-1: the part of p - p_hat the filter on p alone learns
    in j exact samples with sensitivities M_0..M_{j-1} (M (N, 13, 4), R^-1 = `inv_noise`
    (13,), Q = `process_noise`, P now). Linearised, such a sample's innovation is
    M (p - p_hat) (the state and input deviations cancel: model and plant share A and B),
    so the information-form update gives e+ = P+ (P + Q)^-1 e, Phi_j the product."""
    N, n_p = M.shape[0], M.shape[2]
    Phi = np.eye(n_p)
    out = np.zeros((N, n_p, n_p))
    for j in range(1, N):
        prior = P + process_noise
        info = np.linalg.inv(prior) + M[j - 1].T @ (inv_noise[:, None] * M[j - 1])
        P = np.linalg.inv(info)
        Phi = P @ np.linalg.solve(prior, Phi)
        out[j] = np.eye(n_p) - Phi
    return out


def hover_input(vehicle: VehicleConfig, payload_mass_kg: float) -> float:
    """u_h = m g / (4 k_f) per rotor, in input units, for the payload `payload_mass_kg`."""
    mass = vehicle.mass_robot_kg + payload_mass_kg
    return mass * vehicle.gravity_m_s2 / (4 * vehicle.thrust_coefficient
                                         * vehicle.input_scale_rad2_s2)


def make_estimator(vehicle: VehicleConfig, period_s: float, deviation_max,
                   config: EstimationConfig, odometry_noise_std=None,
                   command_timing_std_s: float = 0.0, outlier_probability: float = 0.0,
                   exact_samples: bool | None = None) -> ParameterEstimator | None:
    """The estimator that `config` asks for, or None when estimation is off;
    `odometry_noise_std` (r, v, q, w) the state estimates' noise, `command_timing_std_s`
    how well the time a command took effect is known, `outlier_probability` the innovation
    gate's false-alarm rate (defaults: none, exactly, no gate: the in-process sim);
    `exact_samples`: the samples are the plant's states one period apart with the command
    in effect at once (the in-process loops; the service passes False; None: exactly when
    there is no noise, no timing uncertainty and no gate, the in-process defaults), which
    `estimation.exact_sample_noise` may give the model's own one-step error as R. With
    noise, the joint filter on (x, p) (`flightctl.joint_estimation`): the state estimates
    are then measurements of x, not x itself."""
    if not config.enabled:
        return None
    if odometry_noise_std is not None and np.any(np.asarray(odometry_noise_std) > 0):
        from flightctl.joint_estimation import JointParameterEstimator

        return JointParameterEstimator(vehicle, period_s, deviation_max, config,
                                       odometry_noise_std, command_timing_std_s,
                                       outlier_probability)
    if exact_samples is None:
        exact_samples = command_timing_std_s == 0.0 and outlier_probability == 0.0
    return ParameterEstimator(vehicle, period_s, deviation_max, config, odometry_noise_std,
                              command_timing_std_s, outlier_probability,
                              exact_samples=exact_samples)
