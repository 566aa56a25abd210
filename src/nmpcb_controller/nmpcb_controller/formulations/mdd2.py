"""MDD-II (Thirugnanam et al., ICRA 2022): the car's true rectangle against convex polygons.

The rectangle {p + R(theta) z : G z <= g} meets convex polygons through the polytope-to-polytope
dual:

    -g^T mu + (A t(x_k) - b)^T lam - m >= omega gamma^k (h_i - m),
    G^T mu + R(theta)^T A^T lam = 0,  ||A^T lam|| <= 1,  lam, mu >= 0,

with m the clearance margin and h_i the rectangle's distance at the current state; where the
rectangle is already nearer than m to what the kept facets bound, m and h are the distance it
has (`decay_start`).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from nmpcb_common.geometry import polygon_distance
from nmpcb_controller.formulations.block import Cover, ObstacleBlock, facing_facets, point_on_axis

# The rectangle in the car's frame, centred: G z <= g on its +x, +y, -x, -y faces.
G = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


class Block(ObstacleBlock):
    def __init__(self, params, vehicle):
        super().__init__(params, vehicle)
        # Only for ranking the obstacles by nearness; the constraint is the rectangle's own.
        self.cover = Cover.capsule(vehicle, params.cover_tolerance)
        self.columns = 1
        self.margins = np.array([params.clearance_margin])
        self._g = np.array([vehicle.length / 2, vehicle.width / 2, vehicle.length / 2, vehicle.width / 2])
        self._centre_offset = vehicle.centre_offset

    def stage(self, k, slots, facets, Xk, Xprev, A, b, h, m, omega, var):
        K, S = slots, facets
        bound = self.params.dual_bound
        lam = var('lam', k, (K, S), 0.0, bound)
        mu = var('mu', k, (K, 4), 0.0, bound)
        decay = self.params.gamma ** k
        centre = point_on_axis(Xk, self._centre_offset)
        th = Xk[3]
        rot_t = ca.vertcat(ca.horzcat(ca.cos(th), ca.sin(th)), ca.horzcat(-ca.sin(th), ca.cos(th)))
        cbf, sep, norm = [], [], []
        for i in range(K):
            Ai, bi = A[i * S:(i + 1) * S, :], b[i * S:(i + 1) * S, k]
            li, mi = lam[i * S:(i + 1) * S], mu[i * 4:(i + 1) * 4]
            dist = -ca.dot(self._g, mi) + ca.dot(ca.mtimes(Ai, centre) - bi, li)
            cbf.append(dist - m[i] - omega[i] * decay * (h[i] - m[i]))
            sep.append(ca.mtimes(G.T, mi) + ca.mtimes(rot_t, ca.mtimes(Ai.T, li)))
            norm.append(ca.sumsqr(ca.mtimes(Ai.T, li)))
        return K * (S + 4), [('cbf', ca.vertcat(*cbf), (K, 1), 0.0, np.inf),
                             ('separation', ca.vertcat(*sep), (K, 2), 0.0, 0.0),
                             ('dual_norm', ca.vertcat(*norm), K, -np.inf, 1.0)]

    def distances(self, state, polygons, disc):
        return self.reach(state, polygons)

    def reach_points(self, state):
        return self.vehicle.footprint(state[0], state[1], state[3]).vertices

    def reach(self, state, sets):
        rect = self.vehicle.footprint(state[0], state[1], state[3])
        return np.array([polygon_distance(rect, s) for s in sets]).reshape(-1, 1)

    def initial_duals(self, w, index, stages, slot, states, A, b):
        steps = stages['lam']
        th = states[steps, 3]
        heading = np.column_stack([np.cos(th), np.sin(th)])
        centre = states[steps, :2] + self._centre_offset * heading
        facet = facing_facets(centre, A, b[steps])
        # mu >= 0 on the rectangle's +x, +y, -x, -y faces with G^T mu = -R(theta)^T a_facet.
        a = A[facet]
        body = -np.column_stack([heading[:, 0] * a[:, 0] + heading[:, 1] * a[:, 1],
                                 -heading[:, 1] * a[:, 0] + heading[:, 0] * a[:, 1]])
        w[index['mu'][:, slot]] = np.column_stack([np.maximum(body, 0), np.maximum(-body, 0)])
        w[index['lam'][:, slot]] = np.eye(len(A))[facet]
