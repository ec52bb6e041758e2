"""What ProxQP's closest-feasible mode does with the box, on a QP small enough to solve by
hand: min 1/2 eps |x|^2 s.t. 0 <= x <= 1 (the box: an input bound) and x_0 >= 2 (a row).
With the box hard the closest feasible point is x_0 = 1 (row violation 1); with the box
relaxed as well, x_0 = 1.5 (each violated by 0.5: the least-squares shift of both).
The same problem with the bounds as rows multiplied by W (equilibration off) instead of the
box. Usage: python box_probe.py > data/box_probe.txt"""

import numpy as np
import proxsuite

print(f"proxsuite {proxsuite.__version__}")
H, g = 1e-2 * np.eye(2), np.zeros(2)
C, lo, hi = np.array([[1.0, 0.0]]), np.array([2.0]), np.array([1e20])
bl, bu = np.zeros(2), np.ones(2)
for W in (None, 1.0, 1e2, 1e4):
    for max_iter in (50, 1000):
        if W is None:
            qp = proxsuite.proxqp.dense.QP(2, 0, 1, True)
        else:
            qp = proxsuite.proxqp.dense.QP(2, 0, 3, False)
        s = qp.settings
        s.eps_abs, s.eps_rel, s.max_iter = 1e-8, 0.0, max_iter
        s.primal_infeasibility_solving = True
        if W is None:
            qp.init(H, g, None, None, C, lo, hi, bl, bu)
        else:
            qp.init(H, g, None, None, np.vstack([C, W * np.eye(2)]), np.r_[lo, W * bl],
                    np.r_[hi, W * bu], compute_preconditioner=False)
        qp.solve()
        r = qp.results
        print(f"{'box' if W is None else f'bounds as rows x W={W:g}'}, max_iter {max_iter}: "
              f"{r.info.status.name}, {r.info.iter} iterations ({r.info.iter_ext} outer), "
              f"x_0 = {r.x[0]:.9f} (input bound violated by {max(0.0, r.x[0] - 1):.2e}), "
              f"shifts si = {np.array2string(np.array(r.si), precision=3)}, "
              f"pri_res {r.info.pri_res:.2e}")
