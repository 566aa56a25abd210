"""The bound on each slot's reach from its halfspaces alone: never above the exact reach, and it decides the same."""
import math

import numpy as np
import pytest

from nmpcb_common.geometry import ConvexPolygon
from nmpcb_common.vehicle import VehicleParams
from nmpcb_controller.controller import MpcController
from nmpcb_controller.ocp import PAD_OFFSET, MpcParams

VEHICLE = VehicleParams()


def _slots(rng, controller, state, count):
    """Random polygons around the car, each with the facets the controller would keep facing a point ahead."""
    S = controller.params.facets_per_obstacle
    polygons, A, b = [], np.zeros((count, S, 2)), np.full((count, S), PAD_OFFSET)
    ahead = np.array([[state[0] + 3.0 * math.cos(state[3]), state[1] + 3.0 * math.sin(state[3])]])
    for s in range(count):
        centre = state[:2] + rng.uniform(0.5, 4.0) * np.array([math.cos(a := rng.uniform(-math.pi, math.pi)),
                                                                 math.sin(a)])
        angles = np.sort(rng.uniform(0, 2 * math.pi, rng.integers(3, 12)))
        poly = ConvexPolygon.from_points(centre + rng.uniform(0.2, 1.5) * np.column_stack([np.cos(angles),
                                                                                           np.sin(angles)]))
        facets = controller._facets(poly, ahead)
        A[s, :len(facets)], b[s, :len(facets)] = poly.A[facets], poly.b[facets]
        polygons.append(poly)
    return polygons, A, b


@pytest.mark.parametrize('formulation', ['mdd1', 'mdd2', 'mpc_dcbf'])
def test_the_reach_bound_is_never_above_the_reach_and_gives_the_same_decay_start(formulation):
    controller = MpcController(MpcParams(formulation=formulation, solver='ipopt'), VEHICLE)
    block = controller.problems[1].block
    rng = np.random.default_rng(11)
    skipped = inside = 0
    for _ in range(300):
        state = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), 1.0, rng.uniform(-math.pi, math.pi)])
        polygons, A, b = _slots(rng, controller, state, int(rng.integers(1, 6)))
        exact = block.reach(state, controller._slot_sets(state, A, b, polygons))
        bound = block.reach_bound(state, A, b)
        assert np.all(bound <= exact + 1e-9)
        near = (bound < block.margins).any(axis=1)
        combined = np.where(near[:, None], exact, bound)
        h = np.full_like(exact, 5.0)
        assert all(np.array_equal(x, y) for x, y in zip(block.decay_start(h, combined), block.decay_start(h, exact)))
        skipped += int((~near).sum())
        inside += int((exact < block.margins).any(axis=1).sum())
    if formulation != 'mpc_dcbf':
        # Both cases are exercised: slots the bound settles, and slots within a margin.
        assert skipped > 0 and inside > 0
