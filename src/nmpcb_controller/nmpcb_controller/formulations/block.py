"""The interface every obstacle-avoidance block of the OCP implements, and the car's disc cover.

The disc cover of the car is the one the point-robot blocks share.

The OCP builder (nmpcb_controller.ocp) owns the states, inputs, dynamics, costs and the relaxation
omega (one per slot, step and distance column, with the cost p_omega (omega - 1)^2 of eq. 26c: a
column's own, so that one distance inside its margin and another outside do not ask opposite
things of one omega); a block adds, for each step k = 1..N_CBF and each of the K obstacle slots
(S halfspaces A y <= b each), its own decision variables and constraints, and says how it
measures the distances h at the current state that the DCBF decays from.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, List, Sequence, Tuple

import casadi as ca
import numpy as np

from nmpcb_common.geometry import ConvexPolygon
from nmpcb_common.vehicle import VehicleParams

# How much nearer than it is now a car inside its margin may plan to come: the solver's tolerance.
HOLD_TOLERANCE = 1e-3
# (constraint name, expression, index shape, lower bound, upper bound)
Constraint = Tuple[str, ca.SX, object, float, float]
# var(name, stage, shape, lower, upper) -> a new decision variable of the OCP
NewVariable = Callable[..., ca.SX]


@dataclass(frozen=True)
class Cover:
    """Points along the car's axis and the disc radius around each, covering the true rectangle.

    The points are offsets from the rear axle; the OCP keeps each disc the margin off obstacles.
    """

    offsets: np.ndarray
    radius: float

    @classmethod
    def of(cls, vehicle: VehicleParams, discs: int) -> 'Cover':
        """Make `discs` discs, one per equal piece of the car's length, each covering its piece."""
        piece = vehicle.length / discs
        offsets = -vehicle.rear_overhang + piece * (np.arange(discs) + 0.5)
        return cls(offsets, float(np.hypot(piece / 2, vehicle.width / 2)))

    @classmethod
    def capsule(cls, vehicle: VehicleParams, tolerance: float) -> 'Cover':
        """Make two discs near the bumpers whose capsule covers the car, `tolerance` wider than it.

        The segment between the centres, grown by the radius, covers the rectangle: every point of
        the car lies within half its width plus `tolerance` of the segment. Only a block that keeps
        the whole segment off an obstacle (one separating hyperplane for both centres, as MDD-I's
        shared dual does) may use it so; each disc alone does not cover the car.
        """
        radius = vehicle.width / 2 + tolerance
        inset = min(float(np.sqrt(radius ** 2 - (vehicle.width / 2) ** 2)), vehicle.length / 2)
        return cls(np.array([-vehicle.rear_overhang + inset, vehicle.length - vehicle.rear_overhang - inset]), radius)

    def centres(self, states: np.ndarray) -> np.ndarray:
        """Disc centres (..., D, 2) for states (..., >=4) of [x, y, v, theta]."""
        states = np.asarray(states, dtype=float)
        heading = np.stack([np.cos(states[..., 3]), np.sin(states[..., 3])], axis=-1)
        return states[..., None, :2] + self.offsets[:, None] * heading[..., None, :]


def point_on_axis(X, offset: float):
    """Return the point `offset` metres along the car's axis from the rear axle of stage state X."""
    return ca.vertcat(X[0] + offset * ca.cos(X[3]), X[1] + offset * ca.sin(X[3]))


def facing_facets(points: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the facet (index) each point (T, 2) lies farthest outside of.

    Weight 1 on it alone is a feasible dual of the point's distance to the polygon.
    """
    return np.argmax(points @ A.T - b, axis=1)


class ObstacleBlock:
    """One formulation's obstacle constraints.

    `columns` distances per obstacle (one per disc, or one for the whole rectangle), each kept
    `margins[j]` off the obstacle.
    """

    columns: int
    margins: np.ndarray

    cover: Cover      # the points along the car the distances h are measured from

    def __init__(self, params, vehicle: VehicleParams):
        self.params, self.vehicle = params, vehicle

    def stage(self, k: int, slots: int, facets: int, Xk, Xprev, A, b, h, m, omega,
              var: NewVariable) -> Tuple[int, List[Constraint]]:
        """Return the block's variables and constraints at step k.

        The variables come as the number of new entries, made with `var`; the constraints are
        for `slots` obstacles of `facets` halfspaces: A (K S, 2), b (K S, N_CBF + 1), h and m (K
        columns: the distances now and the margins this step, see `decay_start`) are the OCP's
        parameters, omega (K columns) the relaxation of each slot's distances, Xk and Xprev the
        stage states. Column k of b holds the offsets of step k, where each obstacle is
        predicted to be then (the same at every step for a static one).
        """
        raise NotImplementedError

    def distances(self, state: np.ndarray, polygons: Sequence[ConvexPolygon], disc: np.ndarray) -> np.ndarray:
        """Return h (len(polygons), columns), the exact distances at `state` the DCBF decays from.

        `disc` (len(polygons), discs) are the cover discs' centre distances, already measured.
        """
        return disc.reshape(-1, self.columns)

    def reach(self, state: np.ndarray, sets: Sequence[ConvexPolygon]) -> np.ndarray:
        """Return (len(sets), columns) the most each distance of the constraint can be at `state`.

        `sets` are what each slot's halfspaces keep the car out of now: the constraint bounds the
        distance to them, which can be less than h (the facets kept make a larger obstacle, and
        a shared dual bounds more than one point).
        """
        raise NotImplementedError

    def reach_points(self, state: np.ndarray) -> np.ndarray:
        """Return the points (P, 2) at `state` whose hull `reach` measures from."""
        raise NotImplementedError

    def reach_bound(self, state: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Return (K, columns) lower bounds of `reach` from the slots' halfspaces A (K, S, 2), b (K, S) alone.

        A slot's set lies inside each of its halfspaces, so the hull of `reach_points` is at
        least as far from the set as from any one of them (rows of A are unit normals, or zero:
        no bound). The exact `reach` clips a polygon per slot; it is needed only where this
        bound is below a margin (`decay_start` reads reach nowhere else).
        """
        points = self.reach_points(state)
        outside = (A @ points.T).min(axis=2) - b
        outside[~A.any(axis=2)] = 0.0
        bound = np.maximum(outside.max(axis=1, initial=0.0), 0.0)
        return np.repeat(bound[:, None], self.columns, axis=1)

    def decay_start(self, h: np.ndarray, reach: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Return (h, m) (K, columns): what each distance decays from and the margin it keeps, this step.

        A car inside a margin by what the constraint can reach (an obstacle seen nearer than
        before, a stop that ran long) cannot regain it in one step, so with its own margin no
        solve is feasible and the car stays braked. There it keeps the distance it has while
        the tracking takes it out; its margin comes back as it leaves.
        """
        inside = reach < self.margins
        return np.where(inside, reach, h), np.where(inside, reach - HOLD_TOLERANCE, self.margins)

    def initial_duals(self, w: np.ndarray, index: dict, stages: dict, slot: int, states: np.ndarray,
                      A: np.ndarray, b: np.ndarray) -> None:
        """Set feasible starting values of the block's variables of a new slot in w.

        It is given the layout (`index[name]` (stages, K, ...) into w, `stages[name]` their
        steps), the expected states (N+1, 4) and the slot's halfspaces A (S, 2) with their offsets
        b (N_CBF + 1, S) at each step.
        """
