"""A prototype tube of the adaptive loop (not in the controller), against the running
rollouts of the estimator-on coverage Monte Carlo (track-A, t = 2 s, the pair).

The fixed-model tubes of the plan at k0: Pi_{j+1} = A_j Pi_j + B_j Theta_j + M_j L,
Theta_j = F_j Pi_j (L L' = W(k0), the controller's tube kernel inputs, captured). In the
running rollouts the QP at k0 + j is linearised at p_hat after j - 1 informative samples,
dp_hat = (I - Phi_{j-1}) dp (learning_gain.py), and its first input moves by G_j dp_hat,
G_j = du_{k0+j}/dp_hat. Here G_j is measured on the controller itself by finite
differences: the reference flight (estimator held at k0) with p_hat bumped by eps e_i after
cycle k0 + j - 2, so that the QP of k0 + j is the first built at the bumped model. Then

    Theta^a_j = F_j Pi^a_j + G_j (I - Phi_{j-1}) L,
    Pi^a_{j+1} = A_j Pi^a_j + B_j Theta^a_j + M_j L

and rho^a_j = the row norms of Theta^a_j. Checks: with G = 0 the kernel's rho is
reproduced; the coverage of the running rollouts by rho^a against by rho.
python adaptive_tube.py [samples]"""
import sys

import numpy as np
from pair_at_2s import pair_at_2s

from flightctl import make_controller
from sitl.closed_loop import fly

samples = int(sys.argv[1]) if len(sys.argv) > 1 else 50
s = pair_at_2s(samples)
probe, sc, N, period, k0, short = s.probe, s.sc, s.N, s.period, s.k0, s.short
dp_at_s, series, p_hat0, W, dps, shift = s.dp_at_s, s.series, s.p_hat0, s.W, s.dps, s.shift


def flown(dp, hold=False, bump=None, capture=None):
    """u (K, 4); the estimator's covariance after each cycle from k0 on."""
    covs = []

    def on_cycle(t, x, u, c):
        k = int(round(t / period))
        if hold and k == k0:
            c.hold_estimate()
        if capture is not None and k == k0:
            kern = c.tube_kernel
            capture.update(A=kern.A.copy(), B=kern.B.copy(), K=kern.K.copy(), ML=kern.M.copy(),
                           w=kern.w.copy(), rho=c.prediction.rho_u.copy(),
                           L=c.param_factor.copy())
        if bump is not None and k == bump[0]:
            c.estimator._state[bump[1]] += bump[2]      # a diagnostic: the model moved by eps
        if k >= k0:
            covs.append(c.estimator.covariance.copy())

    run = fly(short, make_controller("st-mpc", sc), dp=dp, dp_at_s=dp_at_s, on_cycle=on_cycle)
    return run.u, np.array(covs)


# the tubes of the plan at k0 and the held reference
cap = {}
u_held, _ = flown(shift, hold=True, capture=cap)
A, B, K, ML, w = cap["A"], cap["B"], cap["K"], cap["ML"], cap["w"]
assert np.all(w == 1.0)


def tubes(extra):
    """rho (N, 4) with Theta_j = F_j Pi_j + extra_j (4 x 4 in the L coordinates)."""
    Pi = np.zeros((13, 4))
    rho = np.zeros((N, 4))
    for j in range(N):
        Theta = K[j] @ Pi + extra[j]
        rho[j] = np.linalg.norm(Theta, axis=1)
        Pi = A[j] @ Pi + B[j] @ Theta + ML[j]
    return rho


rho_fixed = tubes(np.zeros((N, 4, 4)))
print(f"kernel's rho reproduced: max rel. error "
      f"{np.abs(rho_fixed - cap['rho']).max() / cap['rho'].max():.1e}")

# G_j by finite differences on the controller, eps = sqrt(W_ii)
eps = np.sqrt(np.diag(W))
G = np.zeros((N, 4, 4))
for j in range(2, N):
    for i in range(4):
        u_b, _ = flown(shift, hold=True, bump=(k0 + j - 2, i, eps[i]))
        assert np.abs(u_b[:k0 + j] - u_held[:k0 + j]).max() <= 1e-10
        G[j, :, i] = (u_b[k0 + j] - u_held[k0 + j]) / eps[i]

# the estimator's gain from the running reference's covariances
u_ref, P = flown(shift)
Q = probe.estimator.process_noise
Phi = [np.eye(4)]
for j in range(1, N):
    Phi.append(P[j] @ np.linalg.solve(P[j - 1] + Q, Phi[-1]))
learned = np.eye(4)[None] - np.array(Phi)        # after j informative samples
extra = np.zeros((N, 4, 4))
for j in range(2, N):
    extra[j] = G[j] @ learned[j - 1] @ cap["L"]
rho_adaptive = tubes(extra)
# one sensitivity for the whole horizon, the first one measured (what a controller could
# compute at k0 from its own QP): does G_j vary along the horizon?
extra_one = np.zeros((N, 4, 4))
for j in range(2, N):
    extra_one[j] = G[2] @ learned[j - 1] @ cap["L"]
rho_one = tubes(extra_one)
print("||G_j - G_2|| / ||G_2|| (Frobenius), j = 2..N-1: "
      + " ".join(f"{np.linalg.norm(G[j] - G[2]) / np.linalg.norm(G[2]):.2f}"
                 for j in range(2, N)))
print("G_2 (rows: rotors, columns: gx, gy, gz, m_p; input units per m, m, m, kg):")
print(np.array2string(G[2], precision=3))

dev = np.array([np.abs(flown(shift + dp)[0][k0:k0 + N] - u_ref[k0:k0 + N]) for dp in dps])
half = N // 2
print(f"running rollouts, {samples} samples; stage: rho fixed, rho adaptive, max|du|, "
      f"coverage by fixed / adaptive")
for j in range(N):
    c_f = (dev[:, j] <= rho_fixed[j] + 1e-12).mean()
    c_a = (dev[:, j] <= rho_adaptive[j] + 1e-12).mean()
    print(f"{j:4d}  {rho_fixed[j].max():.3e}  {rho_adaptive[j].max():.3e}  "
          f"{dev[:, j].max():.3e}  {100 * c_f:6.1f} %  {100 * c_a:6.1f} %")
for name, rho in (("fixed", rho_fixed), ("adaptive", rho_adaptive),
                  ("adaptive, G_j = G_2", rho_one)):
    inside = dev <= rho[None] + 1e-12
    per = inside.mean(axis=(0, 2))
    print(f"{name}: stages 1-{half} {100 * inside[:, 1:half + 1].mean():.1f} %, worst "
          f"{100 * per[1:half + 1].min():.1f} % (stage {1 + int(per[1:half + 1].argmin())}), "
          f"whole 1-{N - 1} {100 * inside[:, 1:].mean():.1f} %, worst stage "
          f"{100 * per[1:].min():.1f} % ({1 + int(per[1:].argmin())})")
