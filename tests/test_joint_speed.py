"""The joint filter's compact compiled forms (docs/results/wave3/s13-speed), each against a
reference it was not built from: the looped gain against the unrolled Cholesky form it
replaces and against numpy's algebra on the module docstring's formulas; the conditional
projection against the unconditional one."""

import casadi as ca
import numpy as np
import pytest
from test_estimation import DELTA, P_TRUE

from flightctl.estimation import projection
from flightctl.joint_estimation import (
    NP,
    NQ,
    NX,
    NZ,
    _conditional_shift,
    _projected_if,
    joint_gain,
    joint_gain_looped,
)

OUTPUTS = ("p+", "x+", "C+", "nu", "g", "I", "gate")
P_TRUE_SHIFTED = P_TRUE + 0.8 * DELTA * np.array([1, -1, 1, 1])   # far from the prior


def _gain_inputs(rng, scale=1.0):
    """Inputs of the filter's scale: Pi with variances 1e-8..1e-2 (x and p blocks), G of
    a 20 ms RK4 step (identity-like on the state, M of order 1e-2..1)."""
    A = rng.normal(size=(NZ, NZ)) * np.sqrt(np.logspace(-8, -2, NZ))[:, None]
    Pi = A @ A.T + np.diag(np.logspace(-9, -3, NZ))
    G = np.zeros((NX, NQ + NP))
    G[3:, :NQ] = np.eye(NQ)
    G += 0.02 * rng.normal(size=G.shape) * scale
    pred = rng.normal(size=NX)
    pred[6:10] /= np.linalg.norm(pred[6:10])
    y = pred + 1e-3 * rng.normal(size=NX)
    if rng.uniform() < 0.5:
        y[6:10] *= -1                                   # the other hemisphere: q ~ -q
    noise_var = np.repeat([0.002, 0.01, 0.001, 0.01], [3, 3, 4, 3]) ** 2
    rt = noise_var + np.repeat([1e-7, 3e-6, 5e-8, 2e-7], [3, 3, 4, 3]) ** 2
    return [pred, G, y, rng.normal(size=NP) * 0.01, rng.normal(size=NP) * 0.01, Pi, rt,
            noise_var]


def _numpy_gain(pred, G_vqwp, y, p_i, p0, Pi, rt, sigma):
    """The update of the module docstring's steps 2-3 in numpy (dense inverse of S)."""
    Pi = 0.5 * (Pi + Pi.T)
    G = np.hstack([np.vstack([np.eye(3), np.zeros((NQ, 3))]), G_vqwp])
    M = G_vqwp[:, NQ:]
    y = y.copy()
    if y[6:10] @ pred[6:10] < 0:
        y[6:10] *= -1
    mean_x = pred + M @ (p0 - p_i)
    nu = y - mean_x
    C_xx = G @ Pi @ G.T + np.diag(rt - sigma)
    C_x = np.hstack([C_xx, (G @ Pi)[:, NX:]])
    C = np.vstack([C_x, np.hstack([(G @ Pi)[:, NX:].T, Pi[NX:, NX:]])])
    S_inv = np.linalg.inv(C_xx + np.diag(sigma))
    z = np.r_[mean_x, p0] + C_x.T @ S_inv @ nu
    return [z[NX:], z[:NX], C - C_x.T @ S_inv @ C_x, nu, M.T @ S_inv @ nu,
            M.T @ S_inv @ M, nu @ S_inv @ nu]


@pytest.mark.parametrize("seed", range(6))
def test_looped_gain_is_the_unrolled_cholesky_gain(seed):
    rng = np.random.default_rng(seed)
    args = _gain_inputs(rng, scale=1.0 + seed)
    looped = [np.array(o) for o in joint_gain_looped()(*args)]
    unrolled = [np.array(o) for o in joint_gain()(*args)]
    reference = [np.atleast_2d(o) for o in _numpy_gain(*args)]
    for name, a, b, ref in zip(OUTPUTS, looped, unrolled, reference, strict=True):
        size = max(np.max(np.abs(b)), 1e-300)
        assert np.max(np.abs(a - b)) <= 1e-12 * size, name
        assert np.max(np.abs(a.reshape(ref.shape) - ref)) <= 1e-8 * size, name
    C = looped[2]
    assert np.array_equal(C, C.T)                      # symmetrised exactly
    assert np.all(np.linalg.eigvalsh(C) > 0)


def _projection_inputs(rng, inside):
    A = rng.normal(size=(NP, NP))
    C_pp = A @ A.T * 1e-4 + 1e-6 * np.eye(NP)
    C_xp = rng.normal(size=(NX, NP)) * 1e-3
    lower, upper = np.array([-0.1, -0.1, -0.1, 0.0]), np.array([0.1, 0.1, 0.1, 1.0])
    p = rng.uniform(lower, upper)
    if not inside:
        i = rng.integers(NP)
        p[i] = upper[i] + 0.05 if rng.uniform() < 0.5 else lower[i] - 0.05
    return p, rng.normal(size=NX), C_pp, C_xp, lower, upper


@pytest.mark.parametrize("inside", [True, False])
def test_conditional_projection_is_the_unconditional_one(inside):
    """Inside the box the conditional call keeps (p, x) bit for bit, which the projection
    and the shift by C_xp C_pp^-1 0 also give; outside it is that projection and shift."""
    rng = np.random.default_rng(3 if inside else 4)
    for _ in range(20):
        p, x, C_pp, C_xp, lower, upper = _projection_inputs(rng, inside)
        flag = float(np.all(p >= lower) and np.all(p <= upper))
        assert flag == float(inside)
        q, x_new = (np.array(o).ravel() for o in
                    _projected_if()(flag, p, x, C_pp, C_xp, lower, upper))
        q_ref = np.array(projection()(p, C_pp, lower, upper)).ravel()
        x_ref = x + np.array(_conditional_shift()(C_xp, C_pp, q_ref - p)).ravel()
        if inside:
            assert np.array_equal(q, q_ref) and np.array_equal(q, p)
            assert np.array_equal(x_new, x_ref) and np.array_equal(x_new, x)
        else:
            assert np.all(q >= lower) and np.all(q <= upper) and not np.array_equal(q, p)
            assert np.array_equal(q, q_ref)
            np.testing.assert_allclose(x_new, x_ref, rtol=0, atol=1e-15)


def test_stage_sensitivity_is_the_forward_derivative_and_finite_differences():
    """J [X_vqw; 0 I] against the 14 unrolled forward directions it replaced (to rounding)
    and against central differences of f_c along each direction (x0 + t X e_j, p + t e_p)."""
    from test_estimation import VEHICLE

    from flightctl.joint_estimation import joint_stage, joint_stage_forward
    from flightctl.model import continuous_dynamics

    stage, forward = joint_stage(VEHICLE), joint_stage_forward(VEHICLE)
    f_c = continuous_dynamics(VEHICLE)
    rng = np.random.default_rng(7)
    for _ in range(5):
        x = rng.normal(size=NX)
        x[6:10] /= np.linalg.norm(x[6:10])
        u = rng.uniform(0.3, 0.8, 4)
        p = np.r_[rng.uniform(-0.05, 0.05, 3), rng.uniform(0.0, 0.5)]
        X = rng.normal(size=(NX, NQ + NP))
        f, dX = (np.array(o) for o in stage(x, u, p, X))
        f_ref, dX_ref = (np.array(o) for o in forward(x, u, p, X))
        assert np.array_equal(f, f_ref)
        assert np.max(np.abs(dX - dX_ref)) <= 1e-13 * np.max(np.abs(dX_ref))
        t = 1e-6
        for j in range(NQ + NP):
            dp = np.eye(NP)[j - NQ] if j >= NQ else np.zeros(NP)
            plus = np.array(f_c(x + t * X[:, j], u, p + t * dp)).ravel()
            minus = np.array(f_c(x - t * X[:, j], u, p - t * dp)).ravel()
            np.testing.assert_allclose(dX[:, j], (plus - minus) / (2 * t), rtol=1e-6,
                                       atol=1e-6 * np.max(np.abs(dX[:, j])))


@pytest.mark.parametrize("switched", [False, True])
def test_nested_iterations_are_the_chain_of_conditional_calls(switched):
    """The compiled update (iterations as nested conditional calls) against the chain of
    9e7168b (every iteration a conditional call, outputs selected after each), evaluated by
    CasADi's virtual machine from the same inputs, sample by sample of a noisy flight from
    far off the prior, the held command's update and the switched one's (latency: the
    previous command for the first 30 % of the interval): equal. The one-linearisation
    update differs, so iterations beyond the first were made and compared."""
    from test_estimation import DT, VEHICLE
    from test_joint_estimation import _fly_noisy, _joint

    from flightctl.joint_estimation import joint_update

    est = _joint()
    cfg_iterations, window = 8, 10
    chain = joint_update(VEHICLE, cfg_iterations, window, switched, nested=False)
    single = joint_update(VEHICLE, 1, window, switched, nested=False)
    b = est._switched if switched else est._held
    call = b._call
    worst, differs = [], []

    def checked():
        inputs = [ca.DM(arr.T) for arr in call.inputs]
        call()
        ref = chain.call(inputs)
        one = single.call(inputs)
        worst.append(max(np.max(np.abs(np.array(r).T.reshape(o.shape) - o))
                         for r, o in zip(ref, call.outputs, strict=True)))
        differs.append(np.max(np.abs(np.array(one[0]).T.reshape(call.outputs[0].shape)
                                     - call.outputs[0])))
    b._call = checked
    if switched:
        previous = {"u": None}
        update = est.update

        def late(y, u, y_next):
            u_prev = u if previous["u"] is None else previous["u"]
            previous["u"] = u
            return update(y, u, y_next, DT, u_prev, 0.3 * DT)
        est.update = late
    _fly_noisy([est], lambda k: P_TRUE_SHIFTED, 25, np.random.default_rng(5))
    assert len(worst) == 25 and max(worst) == 0.0
    assert max(differs) > 0.0
