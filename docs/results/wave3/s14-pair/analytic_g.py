"""The sensitivity G = du_0/dp_hat of a QP's first input to its model's parameters, from the
plan's own gain problem (the one F~ comes from), against finite differences on the
controller; and the adaptive-loop tube of adaptive_tube.py with this G (computed once, at
k0) against the running rollouts (track-A, t = 2 s, the pair).

A model change delta moves the QP's defects by M_i delta at every stage and u_ref by
du_h/dm delta_m. The backward Riccati recursion of the gain problem with those affine terms
(P_{i+1} the cost-to-go behind stage i, R~_i the regularised input Hessian, s the
derivative of the cost-to-go's linear term):

    k_i = -(R~_i + B_i' P_{i+1} B_i)^-1 (B_i' (P_{i+1} M_i + s_{i+1}) - H_u,i U),
    s_i = A_i' (P_{i+1} (B_i k_i + M_i) + s_{i+1}),   s_N = 0,   G = k_0,

U = du_ref/dp (4 x 4, the m_p column du_h/dm).
python analytic_g.py [samples]"""
import sys

import numpy as np
from pair_at_2s import pair_at_2s

from flightctl import make_controller
from flightctl.estimation import hover_input
from flightctl.gains import regularised_stage_hessians, riccati_cost_to_go
from sitl.closed_loop import fly

samples = int(sys.argv[1]) if len(sys.argv) > 1 else 50
s = pair_at_2s(samples)
probe, sc, N, period, k0, short = s.probe, s.sc, s.N, s.period, s.k0, s.short
dp_at_s, series, p_hat0, W, dps, shift = s.dp_at_s, s.series, s.p_hat0, s.W, s.dps, s.shift
du_h_dm = (hover_input(sc.vehicle, 1e-3) - hover_input(sc.vehicle, 0.0)) / 1e-3   # linear


def model_sensitivity(problem, M):
    A, B, Hx, Hu, active, varrho = problem
    _, R = regularised_stage_hessians(Hx, Hu, active, varrho)
    P_next = riccati_cost_to_go(A, B, Hx, Hu, active, varrho)
    U = np.zeros((4, 4))
    U[:, 3] = du_h_dm
    s = np.zeros((13, 4))
    for i in range(A.shape[0] - 1, -1, -1):
        P = P_next[i]
        k = -np.linalg.solve(R[i] + B[i].T @ P @ B[i], B[i].T @ (P @ M[i] + s) - Hu[i] @ U)
        s = A[i].T @ (P @ (B[i] @ k + M[i]) + s)
    return k


def flown(dp, hold=False, bump=None, capture=None):
    covs = []

    def on_cycle(t, x, u, c):
        k = int(round(t / period))
        if hold and k == k0:
            c.hold_estimate()
        if capture is not None and k in (k0, k0 + 2):
            problem = tuple(np.copy(a) if isinstance(a, np.ndarray) else a
                            for a in c.last_gain_problem)
            capture[k] = dict(problem=problem, M=c._tube_source[0].M.copy())
            if k == k0:
                kern = c.tube_kernel
                capture.update(A=kern.A.copy(), B=kern.B.copy(), K=kern.K.copy(),
                               ML=kern.M.copy(), L=c.param_factor.copy())
        if bump is not None and k == bump[0]:
            c.estimator._state[bump[1]] += bump[2]
        if k >= k0:
            covs.append(c.estimator.covariance.copy())

    run = fly(short, make_controller("st-mpc", sc), dp=dp, dp_at_s=dp_at_s, on_cycle=on_cycle)
    return run.u, np.array(covs)


cap = {}
u_held, _ = flown(shift, hold=True, capture=cap)
G0 = model_sensitivity(cap[k0]["problem"], cap[k0]["M"])
G2 = model_sensitivity(cap[k0 + 2]["problem"], cap[k0 + 2]["M"])
eps = np.sqrt(np.diag(W))
G2_fd = np.zeros((4, 4))
for i in range(4):
    u_b, _ = flown(shift, hold=True, bump=(k0, i, eps[i]))
    G2_fd[:, i] = (u_b[k0 + 2] - u_held[k0 + 2]) / eps[i]
rel = np.linalg.norm(G2 - G2_fd) / np.linalg.norm(G2_fd)
print(f"QP at k0 + 2: analytic G against finite differences on the controller: "
      f"relative error {rel:.3f} (Frobenius)")
print("analytic G (QP at k0 + 2):\n" + np.array2string(G2, precision=3))
print("finite differences:\n" + np.array2string(G2_fd, precision=3))
print(f"analytic G at k0 against at k0 + 2: {np.linalg.norm(G0 - G2) / np.linalg.norm(G2):.3f}")

u_ref, P = flown(shift)
Q = probe.estimator.process_noise
Phi = [np.eye(4)]
for j in range(1, N):
    Phi.append(P[j] @ np.linalg.solve(P[j - 1] + Q, Phi[-1]))
learned = np.eye(4)[None] - np.array(Phi)
A, B, K, ML, L = cap["A"], cap["B"], cap["K"], cap["ML"], cap["L"]


def tubes(G):
    Pi, rho = np.zeros((13, 4)), np.zeros((N, 4))
    for j in range(N):
        Theta = K[j] @ Pi + (G @ learned[j - 1] @ L if j >= 2 else 0.0)
        rho[j] = np.linalg.norm(Theta, axis=1)
        Pi = A[j] @ Pi + B[j] @ Theta + ML[j]
    return rho


dev = np.array([np.abs(flown(shift + dp)[0][k0:k0 + N] - u_ref[k0:k0 + N]) for dp in dps])
half = N // 2
for name, rho in (("fixed", tubes(np.zeros((4, 4)))), ("adaptive, analytic G at k0",
                                                        tubes(G0))):
    inside = dev <= rho[None] + 1e-12
    per = inside.mean(axis=(0, 2))
    ratio = dev.max(axis=(0, 2))[1:] / rho.max(axis=1)[1:]
    print(f"{name}: stages 1-{half} {100 * inside[:, 1:half + 1].mean():.1f} %, worst "
          f"{100 * per[1:half + 1].min():.1f} % (stage {1 + int(per[1:half + 1].argmin())}), "
          f"whole 1-{N - 1} {100 * inside[:, 1:].mean():.1f} %, worst stage "
          f"{100 * per[1:].min():.1f} % ({1 + int(per[1:].argmin())}); max|du|/rho_max "
          f"{ratio.min():.2f}..{ratio.max():.2f}")
