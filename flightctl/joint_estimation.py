"""The parameter estimator for noisy state estimates: a joint filter on (x, p).

`ParameterEstimator` takes each state estimate as the exact start of its one-step
prediction. With the odometry noise n of `flightctl sitl --noise` that is wrong twice
over (docs/results/estimation/noise_consistency.md):

* the innovation y_{k+1} - f(y_k, u_k, p) = n_{k+1} - A n_k + M dp shares n_{k+1} with
  the next one (correlation about -1/2): where M changes slowly (gx, gy at hover) the
  noise telescopes and the filter's std overstates the error 5-10 times;
* M is evaluated at the noisy y_k: regressors driven by the noise (gz shows only in
  roll/pitch rates and accelerations) look like information that is not there, and gz
  and m_p end up 1.7-2.3 times overconfident.

Both are the same omission: the true state x_k is unknown. This filter estimates it
with p. Its state is (x, p), 17-dimensional; the vehicle state follows the controller's
own model x_{k+1} = f(x_k, u_k, p) + w (w the model's one-step error, `model_error_std`),
p a random walk, and the state estimates are measurements y_k = x_k + n_k (n the
odometry noise, `estimate.noise_std`). Per sample:

1. Iterated linearisation in p (Gauss-Newton at the measured start, as the p-only
   filter does, for the CoM terms' curvature), the x part held at the start (its
   correction is of the order of the noise): pred, G = [A M] = d f / d(x, p).
2. The predicted joint of (x_{k+1}, p), linearised there: mean (pred + M (p0 - p_i),
   p0), covariance C = [[G Pi G' + Q, (G Pi)_p'], [(G Pi)_p, Pi_pp]]; the linear update
   with y_{k+1}: S = C_xx + Sigma, K = C_{:,x} S^-1.
3. The jump test of the p-only filter on the white innovations of this one: g = M' S^-1 nu,
   I = M' S^-1 M, summed over the window; the gate nu' S^-1 nu (chi^2, 13 dof).
4. The projection of p onto the physical set in the metric of its covariance, x moved by
   its conditional mean given that p.

With `estimation.mhe_start_samples` K > 0 the first K samples of a chain (start, reset,
detected change) are the moving-horizon start (`MovingHorizonStart`): after each, (x, p)
and its covariance are replaced by the batch MAP of the window, relinearised at its own
optimum, which the steps above, linearised once per sample, are not when the initial error
is large (docs/results/wave3/s10-consistency, s10-mhe); the filter continues from it.
A short start, K = 5 with `mhe_cycle_steps` 2 (at most max(1, 2 // n) Gauss-Newton
evaluations at the window's n-th sample, each from the filter's one-step update of the
previous optimum, one compiled call per sample: `mhe_gauss_newton`), is nearly as consistent
as K = 25 on track-B and A (docs/results/wave3/s11-start). Its cycles (s12-start): the
filter's own update with one linearisation (its `single` input: the same compiled code,
not a second library, which the start's first cycle would run cold), then the window's
step, compiled into the filter's library so that both share the RK4 stage's code, its
17 x 17 algebra one shared MX function (LDL'), the tube factor from the same call; every
path is run once at construction (`_warm_up`). 0.09-0.17 ms in cycles 2-5 of a chain and
0.150-0.19 ms in the first (its code cold; replayed, load 6-9): not below the issue's
0.15 ms per cycle in that cycle, so opt-in (`mhe_start_samples` 0 by default).

In flight the QPs between two updates evict the estimator's code, and an update's cost is
mostly fetching it (the same call made twice in a row: 0.2 ms, then 0.04;
docs/results/wave3/s13-speed). So the compiled update is kept small rather than
straight-line: the gain's products are small SX kernels called per column
(`joint_gain_looped`; the unrolled `joint_gain` is the tests' reference), the RK4 stage
carries its sensitivity through the explicit sparse Jacobian, the iterations are nested
conditional calls, the projection runs only for p outside the box: ~205 kB of code per
update instead of ~365, 0.63-0.82 of the in-flight cost at the same estimates (to 1e-14),
still 0.16-0.18 ms per cycle at load 10-14.

With zero odometry noise the filter is the p-only one (x known exactly), which is what
`make_estimator` then builds. A sample whose start is not the previous sample's end (a
pause, a skipped estimate) starts the chain again from its measurement.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from flightctl import codegen
from flightctl.config import VehicleConfig
from flightctl.estimation import (
    NP,
    NX,
    QUAT,
    EstimatorUpdate,
    ParameterEstimator,
    _Buffers,
    _per_component,
    _spd_inverse,
    capped_factor,
    glr_statistic,
    hover_input,
    projection,
)
from flightctl.model import continuous_dynamics

NZ = NX + NP      # the joint state (x, p)
RELINEARISE_BOX = 1e-3   # another Gauss-Newton step after a step above this * Delta p_max


NQ = NX - 3       # the state's directions the model depends on: (v, q, w); r enters nothing


@functools.lru_cache(maxsize=8)
def joint_stage(vehicle: VehicleConfig) -> ca.Function:
    """(x, u, p, X) -> (f_c, df_c/dx X + df_c/dp [0 I]): an RK4 stage carrying the
    sensitivity X = dx/d(v0, q0, w0, p) (13 x 14). The sensitivity to the initial
    position is not carried: f_c does not depend on r, so dx+/dr0 = [I; 0] exactly.
    f_c, its sparse Jacobian J = df_c/d(v, q, w, p) (93 nonzeros) and J [X_vqw; 0 I] in
    straight-line code (6.2k operations), not 14 forward directions of f_c (8.1k): less code
    for an update to fetch cold in flight and fewer instructions (docs/results/wave3/
    s13-speed); the same derivative to rounding (`tests/test_joint_speed.py`).
    One Function per vehicle: every function that calls it and is compiled into the same
    library shares its code (the filter's and the start's, `_compiled`)."""
    f_c = continuous_dynamics(vehicle)
    x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", 4), ca.SX.sym("p", NP)
    X = ca.SX.sym("X", NX, NQ + NP)
    f = f_c(x, u, p)
    J = ca.jacobian(f, ca.vertcat(x[3:], p))
    dX = ca.mtimes(J[:, :NQ], X[3:, :]) + ca.horzcat(ca.SX.zeros(NX, NQ), J[:, NQ:])
    return ca.Function("joint_stage", [x, u, p, X], [f, ca.densify(dX)])


def joint_stage_forward(vehicle: VehicleConfig) -> ca.Function:
    """`joint_stage` as 14 forward directions of f_c (SX, unrolled): the form it replaced,
    kept as the tests' reference."""
    f_c = continuous_dynamics(vehicle)
    x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", 4), ca.SX.sym("p", NP)
    X = ca.SX.sym("X", NX, NQ + NP)
    f = f_c(x, u, p)
    seed_p = ca.horzcat(ca.SX.zeros(NP, NQ), ca.SX.eye(NP))
    return ca.Function("joint_stage_forward", [x, u, p, X],
                       [f, ca.jtimes(f, ca.vertcat(x, p), ca.vertcat(X, seed_p))])


def _rk4(stage, x, u, p, h, X):
    k1, d1 = stage(x, u, p, X)
    k2, d2 = stage(x + h / 2 * k1, u, p, X + h / 2 * d1)
    k3, d3 = stage(x + h / 2 * k2, u, p, X + h / 2 * d2)
    k4, d4 = stage(x + h * k3, u, p, X + h * d3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), X + h / 6 * (d1 + 2 * d2 + 2 * d3 + d4)


def joint_model(vehicle: VehicleConfig, switched: bool) -> ca.Function:
    """(x, u, p, h[, u_prev, h_prev, timing_var]) -> (f, df/d(v, q, w, p) (13 x 14),
    extra variance of the switch time per component); f one RK4 step of h with u held
    (after u_prev for h_prev), as `estimation.gauss_newton_step`."""
    stage, f_c = joint_stage(vehicle), continuous_dynamics(vehicle)
    x, u, p, h = ca.MX.sym("x", NX), ca.MX.sym("u", 4), ca.MX.sym("p", NP), ca.MX.sym("h")
    inputs = [x, u, p, h]
    X = ca.vertcat(ca.MX.zeros(3, NQ + NP),
                   ca.horzcat(ca.MX.eye(NQ), ca.MX.zeros(NQ, NP)))
    start, extra = x, ca.MX.zeros(NX)
    if switched:
        u_prev, h_prev, timing_var = ca.MX.sym("u_prev", 4), ca.MX.sym("h_prev"), ca.MX.sym("tv")
        inputs += [u_prev, h_prev, timing_var]
        start, X = _rk4(stage, x, u_prev, p, h_prev, X)
        extra = timing_var * (f_c(start, u_prev, p) - f_c(start, u, p)) ** 2
    pred, G = _rk4(stage, start, u, p, h, X)
    return ca.Function("joint_model_switched" if switched else "joint_model", inputs,
                       [pred, G, extra])


def _cholesky(H):
    """Lower Cholesky factor of a small SPD SX matrix, unrolled, as nested lists."""
    n = H.shape[0]
    L = [[0.0] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = ca.sqrt(H[j, j] - sum(L[j][k] ** 2 for k in range(j)))
        for i in range(j + 1, n):
            L[i][j] = (H[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    return L


def _forward_solve(L, B):
    """L^-1 B for the lower factor L (nested lists) and an SX matrix B."""
    n, rows = len(L), []
    for i in range(n):
        row = B[i, :]
        for k in range(i):
            row = row - L[i][k] * rows[k]
        rows.append(row / L[i][i])
    return ca.vertcat(*rows)


def _symmetric_product(A, B):
    """A B' for a product known to be symmetric: each entry of the upper triangle once."""
    n = A.shape[0]
    out = ca.SX.zeros(n, n)
    for i in range(n):
        for j in range(i, n):
            out[i, j] = out[j, i] = ca.dot(A[i, :].T, B[j, :].T)
    return out


def joint_gain() -> ca.Function:
    """(pred, G_vqwp, y, p_i, p0, Pi, Q + Sigma (13), Sigma (13)) -> the update of step 2
    and the test quantities of step 3: (p+, x+, C+ (17 x 17), nu, g, I, gate). S is used
    through its Cholesky factor L: with W = L^-1 C_{x,:}, K S K' = W'W."""
    pred, G_vqwp, y = ca.SX.sym("pred", NX), ca.SX.sym("G", NX, NQ + NP), ca.SX.sym("y", NX)
    p_i, p0 = ca.SX.sym("p_i", NP), ca.SX.sym("p0", NP)
    Pi_in, rt, sigma = ca.SX.sym("Pi", NZ, NZ), ca.SX.sym("rt", NX), ca.SX.sym("sigma", NX)
    Pi = 0.5 * (Pi_in + Pi_in.T)
    G = ca.horzcat(ca.vertcat(ca.SX.eye(3), ca.SX.zeros(NQ, 3)), G_vqwp)   # d x+/d(x, p)
    M = G_vqwp[:, NQ:]
    sign = ca.if_else(ca.dot(y[QUAT], pred[QUAT]) < 0, -1, 1)
    y_aligned = ca.vertcat(y[0:6], sign * y[QUAT], y[10:13])
    mean_x = pred + ca.mtimes(M, p0 - p_i)               # E[x_{k+1}] linearised at p_i
    nu = y_aligned - mean_x
    GPi = ca.mtimes(G, Pi)                               # (13, 17) = Cov(x_{k+1}, z)
    C_xx = _symmetric_product(GPi, G) + ca.diag(rt - sigma)   # G Pi G' + Q
    C_x = ca.horzcat(C_xx, GPi[:, NX:])                  # Cov(x_{k+1}, (x_{k+1}, p))
    C = ca.vertcat(C_x, ca.horzcat(GPi[:, NX:].T, Pi[NX:, NX:]))
    L = _cholesky(C_xx + ca.diag(sigma))
    W = _forward_solve(L, C_x)                           # (13, 17)
    e = _forward_solve(L, nu)                            # whitened innovation
    LM = _forward_solve(L, M)
    C_new = C - _symmetric_product(W.T, W.T)
    z_new = ca.vertcat(mean_x, p0) + ca.mtimes(W.T, e)
    return ca.Function("joint_gain", [pred, G_vqwp, y, p_i, p0, Pi_in, rt, sigma],
                       [z_new[NX:], z_new[:NX], C_new, nu,
                        ca.mtimes(LM.T, e), ca.mtimes(LM.T, LM), ca.dot(e, e)])


@functools.lru_cache(maxsize=8)
def _kernel(name: str, rows: int, cols: int, transposed: bool = False,
            lower_solve: bool = False) -> ca.Function:
    """A small straight-line SX kernel on one column v: A v (A rows x cols), A' v, or
    L^-1 v (L lower triangular, rows x rows)."""
    if lower_solve:
        L, b = ca.SX.sym("L", rows, rows), ca.SX.sym("b", rows)
        out = []
        for i in range(rows):
            acc = b[i]
            for k in range(i):
                acc = acc - L[i, k] * out[k]
            out.append(acc / L[i, i])
        return ca.Function(name, [L, b], [ca.vertcat(*out)])
    A = ca.SX.sym("A", rows, cols)
    v = ca.SX.sym("v", rows if transposed else cols)
    return ca.Function(name, [A, v], [ca.mtimes(A.T if transposed else A, v)])


def _by_columns(kernel: ca.Function, A, B):
    """[kernel(A, B[:, 0]), ..., kernel(A, B[:, n-1])]: one call of the kernel's code per
    column, A passed by reference (CasADi's map with a shared input copies it per column)."""
    return ca.horzcat(*[kernel(A, B[:, j]) for j in range(B.shape[1])])


@functools.lru_cache(maxsize=1)
def _cholesky_factor() -> ca.Function:
    """The lower Cholesky factor of a 13 x 13 SPD matrix (SX, unrolled: 13^3 / 6 flops)."""
    S = ca.SX.sym("S", NX, NX)
    L = _cholesky(S)
    return ca.Function("joint_cholesky", [S], [ca.vertcat(*[ca.horzcat(*[
        L[i][j] if j <= i else 0 for j in range(NX)]) for i in range(NX)])])


@functools.lru_cache(maxsize=1)
def joint_gain_looped() -> ca.Function:
    """`joint_gain` (same inputs and outputs, the same algebra to rounding: Cholesky
    whitening of S, W = L^-1 C_x, C+ = C - W'W) with its products as small straight-line
    kernels called once per column (`_kernel`, `_by_columns`) instead of one straight-line
    block. In flight the
    QPs between two updates evict the estimator's code, so an update fetches all the code it
    runs: `joint_gain`'s unrolled form is 213 kB of it (of the update's 340 kB) and cost the
    in-flight update 2-4 times its warm time (docs/results/wave3/s13-speed)."""
    pred, G_vqwp, y = ca.MX.sym("pred", NX), ca.MX.sym("G", NX, NQ + NP), ca.MX.sym("y", NX)
    p_i, p0 = ca.MX.sym("p_i", NP), ca.MX.sym("p0", NP)
    Pi_in, rt, sigma = ca.MX.sym("Pi", NZ, NZ), ca.MX.sym("rt", NX), ca.MX.sym("sigma", NX)
    Pi = 0.5 * (Pi_in + Pi_in.T)
    G = ca.densify(ca.horzcat(ca.vertcat(ca.MX.eye(3), ca.MX.zeros(NQ, 3)), G_vqwp))
    M = G_vqwp[:, NQ:]
    sign = ca.if_else(ca.dot(y[QUAT], pred[QUAT]) < 0, -1, 1)
    y_aligned = ca.vertcat(y[0:6], sign * y[QUAT], y[10:13])
    mean_x = pred + ca.mtimes(M, p0 - p_i)               # E[x_{k+1}] linearised at p_i
    nu = y_aligned - mean_x
    product = _kernel("joint_mv", NX, NZ)                # A v, A 13 x 17
    GPi = _by_columns(product, G, Pi)                    # (13, 17) = Cov(x_{k+1}, z)
    C_xx = _by_columns(product, GPi, G.T)                # G Pi G'
    C_xx = 0.5 * (C_xx + C_xx.T) + ca.diag(rt - sigma)   # + Q
    C_x = ca.horzcat(C_xx, GPi[:, NX:])                  # Cov(x_{k+1}, (x_{k+1}, p))
    C = ca.vertcat(C_x, ca.horzcat(GPi[:, NX:].T, Pi[NX:, NX:]))
    L = _cholesky_factor()(C_xx + ca.diag(sigma))
    whitened = _by_columns(_kernel("joint_solve", NX, NX, lower_solve=True), L,
                           ca.horzcat(C_x, nu, M))       # L^-1 [C_x, nu, M]
    W, e, LM = whitened[:, :NZ], whitened[:, NZ], whitened[:, NZ + 1:]
    WtWe = _by_columns(_kernel("joint_mtv", NX, NZ, transposed=True), W, ca.horzcat(W, e))
    WtW = WtWe[:, :NZ]
    C_new = C - 0.5 * (WtW + WtW.T)
    z_new = ca.vertcat(mean_x, p0) + WtWe[:, NZ]
    LMt = _by_columns(_kernel("joint_mtv4", NX, NP, transposed=True), LM, ca.horzcat(LM, e))
    info = LMt[:, :NP]
    return ca.Function("joint_gain", [pred, G_vqwp, y, p_i, p0, Pi_in, rt, sigma],
                       [z_new[NX:], z_new[:NX], ca.densify(C_new), nu,
                        LMt[:, NP], 0.5 * (info + info.T), ca.dot(e, e)])


def _conditional_shift() -> ca.Function:
    """(C_xp, C_pp, dp) -> C_xp C_pp^-1 dp: how x moves when p is moved by dp."""
    C_xp, C_pp, dp = ca.SX.sym("C_xp", NX, NP), ca.SX.sym("C_pp", NP, NP), ca.SX.sym("dp", NP)
    return ca.Function("conditional_shift", [C_xp, C_pp, dp],
                       [ca.mtimes(C_xp, ca.mtimes(_spd_inverse(0.5 * (C_pp + C_pp.T)), dp))])


@functools.lru_cache(maxsize=1)
def _projected_if() -> ca.Function:
    """(inside, p, x, C_pp, C_xp, lower, upper) -> (p projected onto the box, x moved by its
    conditional mean), a conditional call: p inside the box (nearly every sample) is its own
    projection and moves x by exactly 0, so the projection's code (SX, unrolled: 20 kB)
    runs only for a p outside it; in flight every byte of code an update runs is fetched
    cold (docs/results/wave3/s13-speed)."""
    p, x = ca.MX.sym("p", NP), ca.MX.sym("x", NX)
    C_pp, C_xp = ca.MX.sym("C_pp", NP, NP), ca.MX.sym("C_xp", NX, NP)
    lower, upper = ca.MX.sym("lower", NP), ca.MX.sym("upper", NP)
    args = [p, x, C_pp, C_xp, lower, upper]
    p_proj = projection()(p, C_pp, lower, upper)
    project = ca.Function("joint_project", args,
                          [p_proj, x + _conditional_shift()(C_xp, C_pp, p_proj - p)])
    keep = ca.Function("joint_keep", args, [p, x])
    return ca.Function.if_else("joint_projected_if", keep, project)


def joint_state_size(window: int) -> int:
    return NZ + NZ * NZ + (NP + NP * NP) * (1 + window)


def joint_update(vehicle: VehicleConfig, iterations: int, window: int,
                 switched: bool = False, nested: bool = True) -> ca.Function:
    """One whole update of `JointParameterEstimator` as one compiled function (see the
    module docstring for the steps)."""
    model, gain = joint_model(vehicle, switched), joint_gain_looped()
    x, u, y, h = ca.MX.sym("x", NX), ca.MX.sym("u", 4), ca.MX.sym("x_next", NX), ca.MX.sym("h")
    extra_in = ([ca.MX.sym("u_prev", 4), ca.MX.sym("h_prev"), ca.MX.sym("timing_var")]
                if switched else [])
    interval, chain = ca.MX.sym("interval"), ca.MX.sym("chain")
    single = ca.MX.sym("single")      # 1: one linearisation, whatever `iterations` allows
    state = ca.MX.sym("state", joint_state_size(window))
    model_var, noise_var = ca.MX.sym("model_var", NX), ca.MX.sym("noise_var", NX)
    walk_rate, lower, upper = (ca.MX.sym(n, NP) for n in ("walk_rate", "lower", "upper"))
    prior, delta_max = ca.MX.sym("prior", NP, NP), ca.MX.sym("delta_max", NP)
    c, threshold = ca.MX.sym("c"), ca.MX.sym("threshold")

    at = np.cumsum([0, NX, NP, NZ * NZ, NP, NP * NP, NP * window, NP * NP * window])
    x_hat, p0 = state[at[0]:at[1]], state[at[1]:at[2]]
    Pi = ca.reshape(state[at[2]:at[3]], NZ, NZ)
    score_sum, info_sum = state[at[3]:at[4]], ca.reshape(state[at[4]:at[5]], NP, NP)
    scores = ca.reshape(state[at[5]:at[6]], NP, window)
    infos = ca.reshape(state[at[6]:at[7]], NP * NP, window)

    # the start: the chain's estimate of x_k, or (a new chain) the measurement
    fresh = ca.densify(ca.vertcat(ca.horzcat(ca.diag(noise_var), ca.MX.zeros(NX, NP)),
                                  ca.horzcat(ca.MX.zeros(NP, NX), Pi[NX:, NX:])))
    start = ca.if_else(chain, x_hat, x)
    Pi = ca.if_else(chain, Pi, fresh)
    Pi_walk = Pi + ca.diag(ca.vertcat(ca.MX.zeros(NX), walk_rate * interval))

    # step 1: iterate the linearisation in p; each iteration a conditional call
    free = [start, u, y, h, *extra_in, p0, Pi_walk, model_var, noise_var, delta_max]
    a = [ca.MX.sym(f"a{i}", e.sparsity()) for i, e in enumerate(free)]
    a_start, a_u, a_y, a_h, *a_extra = a[:4 + len(extra_in)]
    a_p0, a_Pi, a_mv, a_nv, a_box = a[4 + len(extra_in):]
    p_sym, d_sym = ca.MX.sym("p_i", NP), ca.MX.sym("done")
    pred, G, extra = model(a_start, a_u, p_sym, a_h, *a_extra)
    out = gain(pred, G, a_y, p_sym, a_p0, a_Pi, a_mv + a_nv + extra, a_nv)
    # Relinearise only after a step that is large on the scale of the model's curvature in
    # p (the prior box): converged, each sample moves p by far less than RELINEARISE_BOX
    # of it, so one model evaluation per sample (the p-only filter's rule, a step below 1 %
    # of the posterior std, would take two: noisy samples move p by about std / sqrt(k)).
    small = ca.mmin(ca.fabs(out[0] - p_sym) <= RELINEARISE_BOX * a_box)
    iterate = ca.Function("joint_iterate", [p_sym, d_sym, *a], [*out, small])
    if nested:
        # The iterations as nested conditional calls: iteration k + 1 runs inside the branch
        # taken when iteration k has not converged, and the result is the last one made. The
        # same iterations and result as a chain of `iterations` conditional calls whose
        # outputs are selected after each (e4c643f..9e7168b), without what that chain did for
        # every iteration not taken: zeros for each output and a selection over all of them
        # (an update touched ~8 x 350 doubles for 1-2 iterations made).
        n_out = iterate.n_out() - 1                          # the update's (without `small`)
        o_sym = [ca.MX.sym(f"o{i}", iterate.sparsity_out(i)) for i in range(n_out)]
        s_sym = ca.MX.sym("single")
        level = None
        for k in reversed(range(iterations)):
            o = iterate(p_sym, 0, *a)
            if level is None:         # the last iteration allowed: its result whatever it is
                outputs = o[:n_out]
            else:
                keep = ca.Function(f"joint_done_{k}", [*o_sym, s_sym, *a], o_sym)
                more = ca.Function(f"joint_more_{k}", [*o_sym, s_sym, *a],
                                   level(o_sym[0], s_sym, *a))
                done = o[-1] if k > 0 else ca.logic_or(o[-1], s_sym)
                outputs = ca.Function.if_else(f"joint_next_{k}", keep, more)(
                    done, *o[:n_out], s_sym, *a)
            level = ca.Function(f"joint_iterations_{k}", [p_sym, s_sym, *a], outputs)
        result = [*level(p0, single, *free), None]
    else:   # the chain of 9e7168b, kept as the reference of tests/test_joint_speed.py
        hold = ca.Function("joint_hold", [p_sym, d_sym, *a],
                           [p_sym] + [ca.MX.zeros(iterate.sparsity_out(i))
                                      for i in range(1, iterate.n_out())])
        step_if = ca.Function.if_else("joint_iterate_if", hold, iterate)
        p_i, done, result = p0, ca.MX(0), None
        for it in range(iterations):
            o = step_if(done, p_i, done, *free)
            result = o if result is None else [ca.if_else(done, r, n) for r, n in zip(result, o,
                                                                                      strict=True)]
            # the next iterate: the update's p (a converged or last one ends the loop)
            p_i = ca.if_else(done, p_i, o[0])
            if it == iterations - 1:
                done = ca.MX(1)
            else:
                done = ca.logic_or(done, o[7])
                if it == 0:
                    done = ca.logic_or(done, single)
    p_new, x_new, C_new, nu, g, info, gate, _ = result

    # step 3: the jump test
    score_sum = score_sum + (g - scores[:, 0])
    info_sum = info_sum + (info - ca.reshape(infos[:, 0], NP, NP))
    statistic = glr_statistic()(score_sum, info_sum)
    detected = statistic > threshold
    # step 4: the physical set; x follows p through their correlation
    C_pp, C_xp = C_new[NX:, NX:], C_new[:NX, NX:]
    inside = ca.logic_and(ca.mmin(p_new >= lower), ca.mmin(p_new <= upper))
    p_proj, x_new = _projected_if()(inside, p_new, x_new, C_pp, C_xp, lower, upper)
    # A detected change forgets what was learnt about p and restarts x from the
    # measurement: the filtered x followed the wrong model over the window.
    C_next = ca.if_else(detected, ca.densify(ca.diagcat(ca.diag(noise_var), prior)), C_new)
    x_new = ca.if_else(detected, y, x_new)
    tail = ca.vertcat(score_sum, ca.vec(info_sum), ca.vec(ca.horzcat(scores[:, 1:], g)),
                      ca.vec(ca.horzcat(infos[:, 1:], ca.vec(info))))
    state_next = ca.vertcat(x_new, p_proj, ca.vec(C_next),
                            ca.if_else(detected, 0 * tail, tail))
    L = _capped_factor()(C_next[NX:, NX:], delta_max, c)
    names = (["x", "u", "x_next", "h"] + (["u_prev", "h_prev", "timing_var"] if switched
                                           else [])
             + ["interval", "chain", "single", "state", "model_var", "noise_var",
                "walk_rate", "lower", "upper", "prior", "delta_max", "c", "threshold"])
    inputs = [x, u, y, h, *extra_in, interval, chain, single, state, model_var, noise_var,
              walk_rate, lower, upper, prior, delta_max, c, threshold]
    return ca.Function("joint_update_switched" if switched else "joint_update", inputs,
                       [state_next, gate, nu, statistic, detected, L,
                        Pi_walk[NX:, NX:]], names,
                       ["state_next", "gate", "nu", "statistic", "detected", "L", "P_walk"])


@functools.lru_cache(maxsize=1)
def _capped_factor() -> ca.Function:
    """`capped_factor`, one Function for the filter's update and the start's steps (one
    copy of its code in their library)."""
    return capped_factor()


MHE_CHUNK = 5     # samples per compiled call of the moving-horizon start's fold


def mhe_carry_size() -> int:
    return NX + NX * (NQ + NP) + NZ * NZ + NZ + 1 + NX + NX * NZ


@functools.lru_cache(maxsize=8)
def _mhe_body(vehicle: VehicleConfig, switched: bool) -> ca.Function:
    """One sample of `mhe_chunk`'s fold (one Function per vehicle and timing, so that the
    folds of every window length share its compiled code). MX: the RK4 stage is called,
    not inlined four times, so the code the first (cold) samples run is small (SX
    functions for the RK4 combinations and the accumulation, straight-line code of 120 kB,
    were 10-20 % faster in the later cycles and that much slower in the first,
    docs/results/wave3/s12-start)."""
    stage = joint_stage(vehicle)
    x, Xs = ca.MX.sym("x", NX), ca.MX.sym("X", NX, NQ + NP)
    u, up, hh, p = ca.MX.sym("u", 4), ca.MX.sym("up", 4), ca.MX.sym("hh", 2), ca.MX.sym("p", NP)
    y, w, sel = ca.MX.sym("y", NX), ca.MX.sym("w", NX), ca.MX.sym("sel")
    Hacc, gacc = ca.MX.sym("Hacc", NZ, NZ), ca.MX.sym("gacc", NZ)
    cost, xsel, Tsel = ca.MX.sym("cost"), ca.MX.sym("xsel", NX), ca.MX.sym("Tsel", NX, NZ)
    x1, X1 = _rk4(stage, x, up, p, hh[0], Xs) if switched else (x, Xs)
    x2, X2 = _rk4(stage, x1, u, p, hh[1], X1)
    S = ca.horzcat(ca.vertcat(ca.MX.eye(3), ca.MX.zeros(NQ, 3)), X2)      # d x_j / dz
    sign = ca.if_else(ca.dot(y[QUAT], x2[QUAT]) < 0, -1, 1)
    r = ca.vertcat(y[0:6], sign * y[QUAT], y[10:13]) - x2
    WS = ca.mtimes(ca.diag(w), S)
    carry = [x, Xs, Hacc, gacc, cost, xsel, Tsel]
    out = [x2, X2, Hacc + ca.mtimes(S.T, WS), gacc + ca.mtimes(WS.T, r),
           cost + ca.dot(r, w * r), xsel + sel * x2, Tsel + sel * S]
    c_in = ca.vertcat(*[ca.vec(c) for c in carry])
    body = ca.Function("mhe_body", [c_in, u, up, hh, y, w, sel, p],
                       [ca.vertcat(*[ca.vec(o) for o in out])])
    return body


def mhe_chunk(vehicle: VehicleConfig, length: int, switched: bool) -> ca.Function:
    """`length` samples of the moving-horizon start's Gauss-Newton normal equations:

    (carry, U (4 x L), U_prev (4 x L), H (2 x L): (h_prev, h) per sample, Y (13 x L),
     Wt (13 x L), sel (1 x L), p) -> carry

    carry = (x_j, X_j = d x_j / d(v0, q0, w0, p), J'WJ (17 x 17), J'W r (17), cost,
    x_sel, T_sel = d x_sel / d(x_0, p) (13 x 17)), all column-major. Per sample the
    controller's RK4 model steps x (`switched`: u_prev for h_prev, then u for h; else u
    for h), r = y - x (y's quaternion in x's hemisphere) adds its weighted normal
    equations (Wt 1 / noise variance; zero, with h = 0, on the window's unused samples:
    x stays put), and sel picks the newest sample's state and sensitivity. One fold: no
    Python loop over the chunk's samples."""
    body = _mhe_body(vehicle, switched)
    fold = body.fold(length)
    C = ca.MX.sym("carry", mhe_carry_size())
    U, Up = ca.MX.sym("U", 4, length), ca.MX.sym("U_prev", 4, length)
    Hh, Y = ca.MX.sym("H", 2, length), ca.MX.sym("Y", NX, length)
    Wt, Sel, P = ca.MX.sym("Wt", NX, length), ca.MX.sym("sel", 1, length), ca.MX.sym("p", NP)
    name = "mhe_chunk_switched" if switched else "mhe_chunk"
    return ca.Function(name, [C, U, Up, Hh, Y, Wt, Sel, P],
                       [fold(C, U, Up, Hh, Y, Wt, Sel, ca.repmat(P, 1, length))],
                       ["carry", "U", "U_prev", "H", "Y", "Wt", "sel", "p"], ["carry_next"])


MHE_DIRECT_MAX = 5   # windows of up to this many samples: one compiled call per step


def mhe_gauss_newton(vehicle: VehicleConfig, length: int, switched: bool,
                     steps: int = 1) -> ca.Function:
    """One whole Gauss-Newton step of the moving-horizon start over exactly `length`
    samples, as one compiled call (what `MovingHorizonStart._evaluate` and the numpy algebra
    after it do, without a Python loop or a numpy call: the short windows' fast path):

    (z = (x_0, p), U, U_prev (4 x L), H (2 x L), Y, Wt (13 x (L + 1)), p_prior, P_prior^-1,
     delta_max, c) -> (z + dz, x_L + T_x dz, T H^-1 T' (17 x 17), converged, L)

    H, g the normal equations of the MAP objective at z (`mhe_chunk`'s, plus the prior),
    dz = H^-1 g, T = d(x_L, p)/d(x_0, p) at z, converged: every |dz_i| <= 1e-3 of its
    posterior std (the stopping test of the chunked path), L the tube factor of p's
    covariance (`capped_factor` with delta_max, c: the filter's own output L).

    `steps` > 1: that many Gauss-Newton steps in the one call, every step but the last
    only z += H^-1 g (an LDL' solve of one right-hand side: no inverse, no covariance, no
    stopping test), the last as above: the first sample's two evaluations at the cost of
    one call (always both: the chunked path would stop after the first had it converged,
    a step below 1e-3 of the posterior std)."""
    chunk = mhe_chunk(vehicle, length, switched)
    z, p_prior = ca.MX.sym("z", NZ), ca.MX.sym("p_prior", NP)
    P0i = ca.MX.sym("P_prior_inv", NP, NP)
    delta_max, c_scale = ca.MX.sym("delta_max", NP), ca.MX.sym("c")
    U, Up = ca.MX.sym("U", 4, length), ca.MX.sym("U_prev", 4, length)
    Hh, Y = ca.MX.sym("H", 2, length), ca.MX.sym("Y", NX, length + 1)
    Wt = ca.MX.sym("Wt", NX, length + 1)
    y0, w0 = Y[:, 0], Wt[:, 0]
    X0 = ca.vertcat(ca.MX.zeros(3, NQ + NP), ca.horzcat(ca.MX.eye(NQ), ca.MX.zeros(NQ, NP)))
    sel = ca.DM.zeros(1, length)
    sel[0, length - 1] = 1.0                                  # the newest sample

    def normal_equations(z):
        x0, p = z[:NX], z[NX:]
        sign = ca.if_else(ca.dot(y0[QUAT], x0[QUAT]) < 0, -1, 1)
        r0 = ca.vertcat(y0[0:6], sign * y0[QUAT], y0[10:13]) - x0
        carry = ca.vertcat(x0, ca.vec(X0), ca.vec(ca.diag(ca.vertcat(w0, ca.MX.zeros(NP)))),
                           ca.vertcat(w0 * r0, ca.MX.zeros(NP)), 0, ca.MX.zeros(NX),
                           ca.MX.zeros(NX * NZ))
        return chunk(carry, U, Up, Hh, Y[:, 1:], Wt[:, 1:], sel, p)

    z_i = z
    for _ in range(steps - 1):
        z_i = _mhe_step_only()(normal_equations(z_i), z_i, p_prior, P0i)
    z_next, x_k, C, small = _mhe_algebra()(normal_equations(z_i), z_i, p_prior, P0i)
    L = _capped_factor()(C[NX:, NX:], delta_max, c_scale)
    name = (f"mhe_gn{length}" + (f"x{steps}" if steps > 1 else "")
            + ("_switched" if switched else ""))
    return ca.Function(name, [z, U, Up, Hh, Y, Wt, p_prior, P0i, delta_max, c_scale],
                       [z_next, x_k, C, small, L],
                       ["z", "U", "U_prev", "H", "Y", "Wt", "p_prior", "P_prior_inv",
                        "delta_max", "c"], ["z_next", "x_k", "C", "converged", "L"])


def _normal_equations(c, z, p_prior, P0i):
    """(H (symmetrised), g, x_sel, T_x) of the MAP objective at z from `mhe_chunk`'s carry."""
    at = np.cumsum([0, NX, NX * (NQ + NP), NZ * NZ, NZ, 1, NX, NX * NZ])
    H = ca.reshape(c[at[2]:at[3]], NZ, NZ) + ca.diagcat(ca.MX.zeros(NX, NX), P0i)
    g = c[at[3]:at[4]] - ca.vertcat(ca.MX.zeros(NX), ca.mtimes(P0i, z[NX:] - p_prior))
    return (0.5 * (H + H.T), g, c[at[5]:at[6]], ca.reshape(c[at[6]:at[7]], NX, NZ))


@functools.lru_cache(maxsize=1)
def _mhe_step_only() -> ca.Function:
    """(carry, z, p_prior, P_prior^-1) -> z + H^-1 g: a Gauss-Newton step without the
    covariance (an inner step of `mhe_gauss_newton` with `steps` > 1)."""
    c = ca.MX.sym("carry", mhe_carry_size())
    z, p_prior = ca.MX.sym("z", NZ), ca.MX.sym("p_prior", NP)
    P0i = ca.MX.sym("P_prior_inv", NP, NP)
    H, g, _, _ = _normal_equations(c, z, p_prior, P0i)
    return ca.Function("mhe_step_only", [c, z, p_prior, P0i], [z + ca.solve(H, g, "ldl")])


@functools.lru_cache(maxsize=1)
def _mhe_algebra() -> ca.Function:
    """The Gauss-Newton step after `mhe_chunk`'s fold: (carry, z, p_prior, P_prior^-1) ->
    (z + dz, x_L + T_x dz, T H^-1 T', converged), one Function that every window length's
    `mhe_gauss_newton` calls, so that its code is shared (and warm after the start's
    first cycle) rather than one copy per length. MX (looped) operations, not unrolled:
    the start's first cycle runs this code cold, where its size, not its flops, is the
    cost (an unrolled SX Cholesky version was 3.5 times faster warm and 3 times slower in
    that cycle, docs/results/wave3/s12-start). H is SPD (J'WJ + the prior's weight on p,
    every residual weighted): an LDL' solve, not QR (half the cost)."""
    c = ca.MX.sym("carry", mhe_carry_size())
    z, p_prior = ca.MX.sym("z", NZ), ca.MX.sym("p_prior", NP)
    P0i = ca.MX.sym("P_prior_inv", NP, NP)
    H, g, x_sel, T_x = _normal_equations(c, z, p_prior, P0i)
    Hinv = ca.solve(H, ca.MX.eye(NZ), "ldl")
    Hinv = 0.5 * (Hinv + Hinv.T)
    dz = ca.mtimes(Hinv, g)
    # C = T H^-1 T' with T = [T_x; 0 I] by blocks: (x, x) T_x H^-1 T_x', (x, p) the
    # p columns of T_x H^-1, (p, p) H^-1's own block
    TH = ca.mtimes(T_x, Hinv)
    C_xx = ca.mtimes(TH, T_x.T)
    C_xp = TH[:, NX:]
    C = ca.vertcat(ca.horzcat(0.5 * (C_xx + C_xx.T), C_xp), ca.horzcat(C_xp.T, Hinv[NX:, NX:]))
    small = ca.mmin(ca.fabs(dz) <= 1e-3 * ca.sqrt(ca.diag(Hinv)))
    return ca.Function("mhe_algebra", [c, z, p_prior, P0i],
                       [z + dz, x_sel + ca.mtimes(T_x, dz), ca.densify(C), small],
                       ["carry", "z", "p_prior", "P_prior_inv"],
                       ["z_next", "x_k", "C", "converged"])


@functools.lru_cache(maxsize=8)
def _compiled_mhe(vehicle: VehicleConfig) -> dict[str, ca.Function]:
    return codegen.compile_functions([mhe_chunk(vehicle, MHE_CHUNK, False),
                                      mhe_chunk(vehicle, MHE_CHUNK, True)],
                                     f"joint_mhe_{vehicle.name}",
                                     f"the {vehicle.name} moving-horizon start",
                                     optimisation="-O3")


@functools.lru_cache(maxsize=8)
def _compiled(vehicle: VehicleConfig, iterations: int, window: int,
              start: int = 0) -> dict[str, ca.Function]:
    """The filter's update (held, switched); with `start` (1..MHE_DIRECT_MAX) also the
    short start's Gauss-Newton steps (`mhe_gauss_newton`, every window length up to it) in
    the same library: they share the RK4 stage's code (`joint_stage`, the bulk of both),
    which the filter has just run in the same cycle, so a start cycle does not fetch a
    second copy of it cold (in flight the QPs between two updates evict it)."""
    functions = [joint_update(vehicle, iterations, window),
                 joint_update(vehicle, iterations, window, True)]
    functions += [mhe_gauss_newton(vehicle, n, s) for n in range(1, start + 1)
                  for s in (False, True)]
    if start:     # the first sample's two evaluations (`mhe_cycle_steps` 2) in one call
        functions += [mhe_gauss_newton(vehicle, 1, s, steps=2) for s in (False, True)]
    name = f"joint_estimator_{vehicle.name}" + (f"_start{start}" if start else "")
    return codegen.compile_functions(functions, name,
                                     f"the {vehicle.name} joint (x, p) estimator",
                                     optimisation="-O3")   # dense algebra: 1.35x faster


class JointParameterEstimator(ParameterEstimator):
    """`ParameterEstimator` for noisy state estimates: the filter on (x, p) of the module
    docstring, with the same interface (p_hat, covariance of p, param_weight, update)."""

    def __init__(self, vehicle: VehicleConfig, period_s: float, deviation_max, config,
                 odometry_noise_std, command_timing_std_s: float = 0.0,
                 outlier_probability: float = 0.0):
        super().__init__(vehicle, period_s, deviation_max, config, odometry_noise_std,
                         command_timing_std_s, outlier_probability)
        noise_var = _per_component(self.odometry_noise_std) ** 2
        model_var = _per_component(config.model_error_std) ** 2
        # the jump test sums white innovations now: no allowance for their correlation
        self.jump_threshold = self.jump_threshold * _odometry_gain() / 2.0
        # The start weighs each residual by the odometry noise alone (the model's own error
        # neglected): with an exact block (zero noise) it is not defined; the filter is.
        self.mhe_samples = config.mhe_start_samples if np.all(noise_var > 0) else 0
        direct = 0 < self.mhe_samples <= MHE_DIRECT_MAX
        functions = _compiled(vehicle, config.iterations, config.jump_window,
                              self.mhe_samples if direct else 0)
        self._jstate = np.zeros(joint_state_size(config.jump_window))
        self._p_view = self._jstate[NX:NZ]
        self._p_view.flags.writeable = False
        self._Pi = self._jstate[NZ:NZ + NZ * NZ].reshape(NZ, NZ)     # symmetric
        self._held = _Buffers(functions["joint_update"], state=self._jstate)
        self._switched = _Buffers(functions["joint_update_switched"], state=self._jstate)
        # With a bounded start (`mhe_cycle_steps`), the filter's update during the start is
        # one linearisation (the start's iterations replace its result; it gives their
        # first guess, the outlier gate and the jump test): its iterations would cost as
        # much as the start's own in the first samples, where p moves most. The same
        # compiled update with its `single` input set, not a second library: the start's
        # first cycle (and the one after a detected change) would run that code cold.
        self._single_start = (config.mhe_start_samples > 0 and config.mhe_cycle_steps > 0
                              and np.all(noise_var > 0))
        for b in (self._held, self._switched):
            b.model_var[:], b.noise_var[:] = model_var, noise_var
            b.walk_rate[:] = np.diag(self.random_walk_rate)
            b.lower[:], b.upper[:], b.prior[:] = self.lower, self.upper, self.prior_covariance
            b.delta_max[:], b.c[0] = self._factor.delta, self.confidence_scale
            b.threshold[0] = self.jump_threshold
        self._switched.timing_var[0] = command_timing_std_s**2
        self._last_next: np.ndarray | None = None
        if self.mhe_samples > 0:
            self._mhe = MovingHorizonStart(_compiled_mhe(vehicle), self.mhe_samples, noise_var,
                                           config.mhe_iterations, config.mhe_cycle_steps,
                                           functions if direct else None)
            self._mhe.delta_max[:] = self._factor.delta
            self._mhe.c[0] = self.confidence_scale
        else:
            self._mhe = None
        self._warm_up(vehicle)
        self.reset()

    def _warm_up(self, vehicle: VehicleConfig) -> None:
        """Run a start's worth of updates (and tube factors) here, on a vehicle at rest,
        held and switched, then forget them (`reset` follows): the process's first call of
        each compiled function (its library's pages, its symbols) and of the Python around
        it is then not paid in the first cycles of the first flight (measured: 0.65 ->
        0.18 ms for the start's first cycle, docs/results/wave3/s12-start). The compiled
        functions keep no state between calls, so no estimate changes."""
        x = np.zeros(NX)
        x[QUAT.start] = 1.0
        u = np.full(4, hover_input(vehicle, self.p_nominal[3]))
        for interval in (None, 1.5 * self.period_s):
            self.reset()
            for _ in range(max(self.mhe_samples, 1) + 1):
                self.update(x, u, x, interval, u if interval else None,
                            0.5 * interval if interval else 0.0)
                self.param_factor()
        if self._mhe is not None:
            self._mhe.evaluations = 0
        self.outliers = 0           # counters `reset` keeps (a flight's own)

    @property
    def covariance(self) -> np.ndarray:
        if not hasattr(self, "_Pi"):
            return super().covariance
        return self._Pi[NX:, NX:].copy()

    @covariance.setter
    def covariance(self, P: np.ndarray) -> None:
        if not hasattr(self, "_Pi"):
            ParameterEstimator.covariance.fset(self, P)
            return
        Pi = self._jstate[NZ:NZ + NZ * NZ].reshape(NZ, NZ)
        Pi[NX:, NX:] = P
        Pi[:NX, NX:] = 0.0
        Pi[NX:, :NX] = 0.0
        self._factor_out = None
        mhe = getattr(self, "_mhe", None)
        if mhe is not None and mhe.active and mhe.samples == 0:
            mhe.restart(self._jstate[NX:NZ], P)     # a window not begun: its prior too

    def reset(self, p_hat: np.ndarray | None = None) -> None:
        if not hasattr(self, "_jstate"):
            super().reset(p_hat)
            return
        self._jstate[NX:NZ] = self.p_nominal if p_hat is None else np.asarray(p_hat, float)
        self.covariance = self.prior_covariance
        self._jstate[NZ + NZ * NZ:] = 0.0
        self._last_next = None
        if self._mhe is not None:
            self._mhe.restart(self._jstate[NX:NZ], self.prior_covariance)
        self.jumps = 0
        self._outlier_run = 0

    def _reset_test(self) -> None:
        if hasattr(self, "_jstate"):
            self._jstate[NZ + NZ * NZ:] = 0.0
        else:
            super()._reset_test()

    def update(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
               interval_s: float | None = None, u_prev: np.ndarray | None = None,
               switch_s: float = 0.0) -> EstimatorUpdate:
        b = self._bound_call(interval_s, u_prev, switch_s)
        last = self._last_next
        b.chain[0] = last is not None and (x is last or np.array_equal(x, last))
        b.x[:], b.u[:], b.x_next[:] = x, u, x_next
        mhe = self._mhe
        b.single[0] = self._single_start and mhe.active
        self._last_next = x_next       # the next sample's start, if it chains on
        b()
        if self.outlier_threshold is not None:
            normalised = float(b.gate[0])
            if normalised > self.outlier_threshold:
                self._last_next = None          # x_{k+1} is not known: a new chain
                return self._outlier(b.nu.copy(), normalised, b.P_walk)
            self._outlier_run = 0
        self._jstate[:] = b.state_next
        self._factor_out = b.L
        detected = bool(b.detected[0])
        if detected:
            self.jumps += 1
            if mhe is not None:      # a new start: the window from this measurement
                mhe.restart(self._jstate[NX:NZ], self.prior_covariance)
        elif mhe is not None and mhe.active:
            if not b.chain[0] and mhe.samples > 0:
                mhe.active = False   # a broken chain hands over (the window is one chain)
            else:
                self._mhe_step(mhe, x, u, x_next, b)
        return EstimatorUpdate(b.nu.copy(), float(b.statistic[0]), detected)

    def _mhe_step(self, mhe: MovingHorizonStart, x, u, x_next, b) -> None:
        """The moving-horizon start: the filter's (x, p) and covariance replaced by the
        window's batch MAP, projected onto the physical set as the filter's own update."""
        switched = b is self._switched
        h_prev = float(b.h_prev[0]) if switched else 0.0
        u_prev = b.u_prev if switched else u
        z_x, p, C, L = mhe.add(x, u, u_prev, h_prev, float(b.h[0]), x_next,
                               self._jstate[NX:NZ])     # the filter's update of this sample
        self._jstate[:NX] = z_x
        self._jstate[NX:NZ] = p
        self._Pi[:] = C
        if not ((p >= self.lower).all() and (p <= self.upper).all()):
            C_pp, C_xp = C[NX:, NX:], C[:NX, NX:]
            p_proj = self.project(p, C_pp)
            self._jstate[:NX] += C_xp @ np.linalg.solve(C_pp, p_proj - p)
            self._jstate[NX:NZ] = p_proj
        self._factor_out = L          # of C's p block (the projection moves p only)


class MovingHorizonStart:
    """The batch MAP of (x_0, p) over the first K samples of a chain (a start, a reset, a
    detected payload change): minimise

        sum_j |y_j - x_j(x_0, p)|^2_{Sigma^-1} + |p - p_prior|^2_{P_prior^-1}

    (x_j the controller's RK4 model from x_0 with the commands sent; Sigma the odometry
    noise; the model's own one-step error, ~1e-7 against ~1e-3 noise, neglected) by
    Gauss-Newton relinearised at its own iterate, warm-started at the previous sample's
    optimum. Its Laplace covariance of (x_k, p), T H^-1 T' with T = d(x_k, p)/d(x_0, p) at
    the optimum, is what the recursive filter continues from after the K-th sample
    (docs/results/wave3/s10-consistency/batch_map_probe.py is its offline form). Each
    evaluation runs the model over the samples so far, `MHE_CHUNK` per compiled call."""

    def __init__(self, functions: dict[str, ca.Function], horizon: int, noise_var: np.ndarray,
                 iterations: int, cycle_steps: int = 0,
                 direct: dict[str, ca.Function] | None = None):
        self.K, self.iterations, self.cycle_steps = horizon, iterations, cycle_steps
        self.held = _Buffers(functions["mhe_chunk"])
        self.switched = _Buffers(functions["mhe_chunk_switched"])
        n = -(-horizon // MHE_CHUNK) * MHE_CHUNK       # whole chunks
        # the window, sample j's columns at row j (as the chunks' column-major inputs)
        self.U, self.U_prev = np.zeros((n, 4)), np.zeros((n, 4))
        self.H, self.Y, self.Wt = np.zeros((n, 2)), np.zeros((n + 1, NX)), np.zeros((n + 1, NX))
        self.noise_w = 1.0 / np.asarray(noise_var, float)
        self.p_prior, self.P_prior_inv = np.zeros(NP), np.zeros((NP, NP))
        self.delta_max, self.c = np.zeros(NP), np.zeros(1)   # the tube factor's (direct path)
        # the short windows' fast path: one compiled Gauss-Newton step per window length,
        # reading the window where it lives
        self.direct = None if direct is None else [
            tuple(_Buffers(direct[f"mhe_gn{n}{tail}"], U=self.U[:n], U_prev=self.U_prev[:n],
                           H=self.H[:n], Y=self.Y[:n + 1], Wt=self.Wt[:n + 1],
                           p_prior=self.p_prior, P_prior_inv=self.P_prior_inv,
                           delta_max=self.delta_max, c=self.c)
                  for tail in ("", "_switched"))
            for n in range(1, horizon + 1)]
        # the first sample's two evaluations in one call (with `cycle_steps` 2)
        self.first_two = None if direct is None or "mhe_gn1x2" not in direct else tuple(
            _Buffers(direct[f"mhe_gn1x2{tail}"], U=self.U[:1], U_prev=self.U_prev[:1],
                     H=self.H[:1], Y=self.Y[:2], Wt=self.Wt[:2], p_prior=self.p_prior,
                     P_prior_inv=self.P_prior_inv, delta_max=self.delta_max, c=self.c)
            for tail in ("", "_switched"))
        self.carry = np.zeros(mhe_carry_size())
        self.X0 = np.zeros((NQ + NP, NX))               # column-major d x_0 / d(v0, q0, w0, p)
        self.X0[np.arange(NQ), 3 + np.arange(NQ)] = 1.0
        self.active, self.samples, self.any_switched = False, 0, False
        self.z = np.zeros(NZ)
        self.evaluations = 0           # model evaluations over the window, all samples

    def restart(self, p_prior: np.ndarray, P_prior: np.ndarray) -> None:
        for a in (self.U, self.U_prev, self.H, self.Y, self.Wt):
            a[:] = 0.0
        self.p_prior[:] = p_prior
        self.P_prior_inv[:] = np.linalg.inv(P_prior)
        self.active, self.samples, self.any_switched = True, 0, False

    def _evaluate(self, z: np.ndarray, samples: int):
        """(J'WJ, J'W r, x_sel, T_sel) of the window's first `samples` samples at z."""
        at = np.cumsum([0, NX, NX * (NQ + NP), NZ * NZ, NZ, 1, NX, NX * NZ])
        c = self.carry
        x0, y0 = z[:NX], self.Y[0].copy()
        if y0[QUAT] @ x0[QUAT] < 0:
            y0[QUAT] *= -1
        r0 = y0 - x0
        c[:] = 0.0
        c[at[0]:at[1]] = x0
        c[at[1]:at[2]] = self.X0.ravel()
        H0 = c[at[2]:at[3]].reshape(NZ, NZ)
        H0[np.arange(NX), np.arange(NX)] = self.noise_w
        c[at[3]:at[3] + NX] = self.noise_w * r0
        b = self.switched if self.any_switched else self.held
        b.p[:] = z[NX:]
        sel = np.zeros(MHE_CHUNK)
        for start in range(0, samples, MHE_CHUNK):    # a few chunks, not samples
            part = slice(start, start + MHE_CHUNK)
            b.carry[:] = c
            b.U[:], b.U_prev[:], b.H[:] = self.U[part], self.U_prev[part], self.H[part]
            data = slice(start + 1, start + 1 + MHE_CHUNK)
            b.Y[:], b.Wt[:] = self.Y[data], self.Wt[data]
            sel[:] = 0.0
            if start <= samples - 1 < start + MHE_CHUNK:
                sel[samples - 1 - start] = 1.0
            b.sel[:, 0] = sel
            b()
            c[:] = b.carry_next
        self.evaluations += 1
        return (c[at[2]:at[3]].reshape(NZ, NZ).copy(), c[at[3]:at[4]].copy(),
                c[at[5]:at[6]].copy(), c[at[6]:at[7]].reshape(NZ, NX).T.copy())

    def add(self, x, u, u_prev, h_prev: float, h: float, x_next, p_guess=None):
        """Take sample (x_k, u_k, x_{k+1}) (the first one's x_k the window's y_0); return
        (x_{k+1}, p, covariance of (x_{k+1}, p) (17 x 17), its tube factor or None) at the
        window's optimum.
        `p_guess` (with `cycle_steps`): the iterations start from it instead of the previous
        sample's p (the recursive filter's update of the previous optimum with this sample:
        one linearised step ahead, so that the few iterations the bound allows suffice)."""
        n = self.samples
        if n == 0:
            self.Y[0], self.Wt[0] = x, self.noise_w
            self.z[:NX], self.z[NX:] = x, self.p_prior
        if p_guess is not None and self.cycle_steps > 0:
            self.z[NX:] = p_guess
        self.U[n], self.U_prev[n], self.H[n] = u, u_prev, (h_prev, h)
        self.any_switched |= h_prev > 0.0
        self.Y[n + 1], self.Wt[n + 1] = x_next, self.noise_w
        iterations = self.iterations
        if self.cycle_steps > 0:     # at most cycle_steps model steps (samples) per sample
            iterations = min(iterations, max(1, self.cycle_steps // (n + 1)))
        if self.direct is not None:
            return self._add_direct(n, iterations)
        z, P0i = self.z.copy(), self.P_prior_inv
        for it in range(iterations):
            H, g, x_k, T_x = self._evaluate(z, n + 1)
            H[NX:, NX:] += P0i
            g[NX:] -= P0i @ (z[NX:] - self.p_prior)
            L = np.linalg.cholesky(H)
            Hinv = np.linalg.solve(L.T, np.linalg.solve(L, np.eye(NZ)))
            dz = Hinv @ g
            z += dz
            if np.all(np.abs(dz) <= 1e-3 * np.sqrt(np.diag(Hinv))) or it == iterations - 1:
                break
        # the last step is below 1e-3 std: x_k and T at the optimum to first order in it
        T = np.zeros((NZ, NZ))
        T[:NX] = T_x
        T[NX:, NX:] = np.eye(NP)
        x_k = x_k + T_x @ dz
        C = T @ Hinv @ T.T
        self.z[:] = z
        self.samples = n + 1
        if self.samples >= self.K:
            self.active = False        # the handover: the filter continues from here
        return x_k, z[NX:].copy(), 0.5 * (C + C.T), None

    def _add_direct(self, n: int, iterations: int):
        """`add`'s Gauss-Newton iterations as compiled calls over the n + 1 samples so far
        (`mhe_gauss_newton`): the same steps and stopping test as the chunked path, but
        the first sample's two evaluations are both made, in one call (`first_two`)."""
        held, switched = self.direct[n]
        if n == 0 and iterations == 2 and self.first_two is not None:
            held, switched = self.first_two      # both evaluations, one call
            iterations = 1
            self.evaluations += 1
        b = switched if self.any_switched else held      # its window inputs are bound
        L = n + 1
        b.z[:] = self.z
        for it in range(iterations):
            b()
            self.evaluations += 1
            if b.converged[0] > 0.5 or it == iterations - 1:
                break
            b.z[:] = b.z_next
        self.z[:] = b.z_next
        self.samples = L
        if self.samples >= self.K:
            self.active = False        # the handover: the filter continues from here
        return b.x_k, b.z_next[NX:], b.C, b.L      # views: the caller copies them


def _odometry_gain() -> float:
    from flightctl import estimation

    return estimation.ODOMETRY_NOISE_GAIN
