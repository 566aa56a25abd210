"""MPC-DCBF (the paper's eq. 7), the slow baseline: the primal DCBF.

The constraint is

    h(x_k) - m >= omega gamma (h(x_{k-1}) - m)

with h a smooth (log-sum-exp) maximum of the facet distances of each disc centre, m = disc radius
+ clearance margin. It couples consecutive stages, so it runs with IPOPT.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from nmpcb_controller.formulations.block import Cover, ObstacleBlock, point_on_axis


class Block(ObstacleBlock):
    def __init__(self, params, vehicle):
        super().__init__(params, vehicle)
        # Each disc's distance is its own (no shared hyperplane): the discs must cover the car.
        self.cover = Cover.of(vehicle, params.footprint_discs)
        self.columns = len(self.cover.offsets)
        self.margins = np.full(self.columns, self.cover.radius + params.clearance_margin)

    def _smooth_distance(self, Ai, bi, c):
        # Shifted by the largest term, as log-sum-exp must be: exp of a facet distance times
        # kappa overflows 70 m out, which the solver's trial points reach.
        z = self.params.dcbf_sharpness * (ca.mtimes(Ai, c) - bi)
        top = ca.mmax(z)
        return (top + ca.log(ca.sum1(ca.exp(z - top)))) / self.params.dcbf_sharpness

    def stage(self, k, slots, facets, Xk, Xprev, A, b, h, m, omega, var):
        # The decay runs from the previous stage's own smooth distance, so the first step never
        # asks for more than the car has; neither h nor m enters.
        K, S, D = slots, facets, self.columns
        cbf = []
        for i in range(K):
            # Each side against the obstacle where it is predicted at that side's step.
            Ai, bk, bp = A[i * S:(i + 1) * S, :], b[i * S:(i + 1) * S, k], b[i * S:(i + 1) * S, k - 1]
            for j in range(D):
                m = self.margins[j]
                hk = self._smooth_distance(Ai, bk, point_on_axis(Xk, self.cover.offsets[j]))
                hp = self._smooth_distance(Ai, bp, point_on_axis(Xprev, self.cover.offsets[j]))
                cbf.append(hk - m - omega[i * D + j] * self.params.gamma * (hp - m))
        return 0, [('cbf', ca.vertcat(*cbf), (K, D), 0.0, np.inf)]

    def reach(self, state, sets):
        # Its first step decays from the measured state's own distance: never more than it has.
        return np.full((len(sets), self.columns), np.inf)

    def reach_bound(self, state, A, b):
        return np.full((len(A), self.columns), np.inf)
