"""How the estimate moves in the running rollouts of the estimator-on coverage Monte Carlo
(track-A, 2 s, the pair): the learned part of a sample's dp against the estimator's own
prediction of it. Linearised, with exact samples (the in-process sim), the one-step
prediction error of a flight at p_hat(k0) + dp is nu_j = M_j (dp - dp_hat_j) (the state
and input deviations cancel: model and plant share A, B), and the information-form update
gives e_{j+1} = (I - P_{j+1} M' R^-1 M) e_j = P_{j+1} (P_j + Q)^-1 e_j for e = dp - dp_hat
(Q the random walk over a period), so after j informative samples

    dp_hat_j = (I - Phi_j) dp,   Phi_j = P_j (P_{j-1} + Q)^-1 Phi_{j-1},  Phi_0 = I,

P_j the covariance of the reference flight (it does not depend on the innovations). This is
the estimator's gain over the horizon that a tube of the adaptive loop would have to carry
(Theta_j = F_j Pi_j + G_j (I - Phi_j), G_j = du/dp_hat of the controller), and the
fixed-model tubes leave out.
python learning_gain.py [samples]"""
import sys

import numpy as np
from pair_at_2s import pair_at_2s

from flightctl import make_controller
from sitl.closed_loop import fly

samples = int(sys.argv[1]) if len(sys.argv) > 1 else 20
s = pair_at_2s(samples)
probe, sc, N, period, k0, short = s.probe, s.sc, s.N, s.period, s.k0, s.short
dp_at_s, series, p_hat0, W, dps, shift = s.dp_at_s, s.series, s.p_hat0, s.W, s.dps, s.shift


def flown(dp):
    p_hats, covs = [], []

    def record(t, x, u, c):
        if int(round(t / period)) >= k0:      # after cycle k0 + j's preparation: j samples
            p_hats.append(c.estimator.p_hat.copy())
            covs.append(c.estimator.covariance.copy())

    fly(short, make_controller("st-mpc", sc), dp=dp, dp_at_s=dp_at_s, on_cycle=record)
    return np.array(p_hats)[:N], np.array(covs)[:N]


ref_p, ref_P = flown(shift)
Q = probe.estimator.process_noise
Phi = [np.eye(4)]
for j in range(1, N):
    Phi.append(ref_P[j] @ np.linalg.solve(ref_P[j - 1] + Q, Phi[-1]))
gain = np.eye(4)[None] - np.array(Phi)                        # (N, 4, 4)
err, frac_seen, frac_pred = [], [], []
for dp in dps:
    p, _ = flown(shift + dp)
    learned = p - ref_p
    predicted = gain @ dp
    scale = np.sqrt(dp @ np.linalg.solve(W, dp))                # in W's metric
    winv = np.linalg.inv(W)
    err.append([np.sqrt(d @ winv @ d) / scale for d in learned - predicted])
    frac_seen.append(learned @ dp / (dp @ dp))
    frac_pred.append(predicted @ dp / (dp @ dp))
err, frac_seen, frac_pred = map(np.array, (err, frac_seen, frac_pred))
print(f"track-A, t = 2 s, the pair, {samples} samples in W(k0); j = informative samples taken")
print("   j  learned fraction of dp (median): seen, predicted by (I - Phi_j);  "
      "|seen - predicted| / |dp| in W^-1 (median, max)")
for j in range(N):
    print(f"{j:4d}  {np.median(frac_seen[:, j]):+.3f}  {np.median(frac_pred[:, j]):+.3f}"
          f"   {np.median(err[:, j]):.3f}  {err[:, j].max():.3f}")
