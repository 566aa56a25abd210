"""The TorchScript export of the shipped network gives the eager network's outputs.

The planner's switch to it gives the same plans.
"""
import numpy as np
import torch

from nmpcb_common.vehicle import VehicleParams
from nmpcb_planner.model import export_torchscript, load_checkpoint
from nmpcb_planner.planner import NeuralDubinsPlanner, PlannerParams
from nmpcb_sim.generators import generate_square


def test_exported_network_matches_the_eager_one(tmp_path):
    model = load_checkpoint().model.eval()
    generator = torch.Generator().manual_seed(0)
    reference = torch.rand(2, 32, 4, generator=generator)
    grid = (torch.rand(2, 50, 50, generator=generator) > 0.8).float()
    goal = torch.rand(2, 4, generator=generator)
    path = torch.rand(2, 7, 4, generator=generator)
    with torch.no_grad():
        eager = model(reference, grid, goal, path)
        export_torchscript(model, tmp_path / 'planner.ts')
        loaded = torch.jit.load(str(tmp_path / 'planner.ts'))
        scripted = loaded(reference, grid, goal, path)
    assert eager.shape == scripted.shape == (2, 7, 4)
    assert torch.allclose(eager, scripted, atol=1e-5)


def test_the_planner_plans_the_same_with_torchscript():
    car = VehicleParams()
    scenario = generate_square(3)
    state = np.array([*scenario.start[:2], 2.0, scenario.start[2]])
    plans = []
    for torchscript in (False, True):
        planner = NeuralDubinsPlanner(PlannerParams(torchscript=torchscript), car)
        plans.append([planner.plan(state, scenario.goal, scenario.obstacles, 0.1 * k) for k in range(3)])
    for eager, scripted in zip(*plans):
        assert np.allclose(eager.target, scripted.target, atol=1e-4)
        assert np.allclose(eager.plan.poses, scripted.plan.poses, atol=1e-4)
