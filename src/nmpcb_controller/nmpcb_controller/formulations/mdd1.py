"""MDD-I (the paper's eqs. 13, 22-24): the car as a capsule against convex polygons.

Two points c_j on the car's axis near its bumpers stand for the car, against convex polygons
through the dual of the point-to-polygon distance:

    (A c_j(x_k) - b)^T lam - m >= omega_j gamma^k (h_ij(x_t) - m),  ||A^T lam|| <= 1,  lam >= 0,

the rolled-out eq. (24) with the plain distance on both sides, m = the capsule's radius (half
the car's width plus `cover_tolerance`) + the clearance margin. One dual vector per obstacle and
step serves both points: its hyperplane keeps the segment between them m off the obstacle, and
that segment's capsule covers the true rectangle. Where the segment is already nearer than m
(beside an obstacle), m and h are the distance it has (`decay_start`): no input regains m in
one step.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from nmpcb_common.geometry import segment_distance
from nmpcb_controller.formulations.block import Cover, ObstacleBlock, facing_facets, point_on_axis


class Block(ObstacleBlock):
    def __init__(self, params, vehicle):
        super().__init__(params, vehicle)
        # The one dual per obstacle keeps both centres, so the whole segment between them, on
        # the far side of a separating hyperplane: a capsule, tight across the car.
        self.cover = Cover.capsule(vehicle, params.cover_tolerance)
        self.columns = len(self.cover.offsets)
        self.margins = np.full(self.columns, self.cover.radius + params.clearance_margin)

    def stage(self, k, slots, facets, Xk, Xprev, A, b, h, m, omega, var):
        K, S, D = slots, facets, self.columns
        # A single separating hyperplane with every disc on the far side: any feasible lam bounds
        # each distance from below, so sharing is safe, and it halves the variables.
        lam = var('lam', k, (K, S), 0.0, self.params.dual_bound)
        decay = self.params.gamma ** k
        cbf, norm = [], []
        for i in range(K):
            Ai, bi, li = A[i * S:(i + 1) * S, :], b[i * S:(i + 1) * S, k], lam[i * S:(i + 1) * S]
            for j in range(D):
                c = point_on_axis(Xk, self.cover.offsets[j])
                kept = m[i * D + j]
                cbf.append(ca.dot(ca.mtimes(Ai, c) - bi, li) - kept - omega[i * D + j] * decay * (h[i * D + j] - kept))
            norm.append(ca.sumsqr(ca.mtimes(Ai.T, li)))
        return K * S, [('cbf', ca.vertcat(*cbf), (K, D), 0.0, np.inf),
                       ('dual_norm', ca.vertcat(*norm), K, -np.inf, 1.0)]

    def reach_points(self, state):
        # The shared dual bounds the distance of the segment between the centres, not of each
        # centre: beside an obstacle the segment's middle is the nearest point.
        return self.cover.centres(state)[[0, -1]]

    def reach(self, state, sets):
        first, last = self.reach_points(state)
        gaps = [segment_distance(first, last, s) for s in sets]
        return np.repeat(np.array(gaps, dtype=float).reshape(-1, 1), self.columns, axis=1)

    def initial_duals(self, w, index, stages, slot, states, A, b):
        steps = stages['lam']
        centres = self.cover.centres(states[steps]).mean(axis=1)         # (steps, 2)
        w[index['lam'][:, slot]] = np.eye(len(A))[facing_facets(centres, A, b[steps])]
