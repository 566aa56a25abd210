import dataclasses
import importlib.resources

import pytest
import torch

from nmpcb_common.config import config_params, config_path
from nmpcb_common.vehicle import VehicleParams
from nmpcb_planner.encoding import EncodingParams
from nmpcb_planner.model import (
    SHIPPED_MODEL,
    SHIPPED_SMALL_MODEL,
    DecoderTick,
    ModelParams,
    NeuralDubinsModel,
    load_checkpoint,
    save_checkpoint,
)
from nmpcb_planner.planner import PlannerParams


def _inputs(batch=3, ticks=7, cells=50):
    g = torch.Generator().manual_seed(0)
    return (torch.randn(batch, 32, 4, generator=g), (torch.rand(batch, cells, cells, generator=g) > 0.9).float(),
            torch.randn(batch, 4, generator=g), torch.randn(batch, ticks, 4, generator=g))


def test_shapes():
    model = NeuralDubinsModel(ModelParams()).eval()
    reference, grid, goal, path = _inputs()
    assert model(reference, grid, goal, path).shape == (3, 7, 4)
    state, z = model.encode(reference, grid)
    assert z.shape == (3, ModelParams().feature)
    assert state[0].shape == state[1].shape == (1, 3, ModelParams().hidden)


def test_carried_decoder_state_equals_reading_the_whole_path():
    """Run time keeps the decoder's state from tick to tick instead of re-reading the history."""
    model = NeuralDubinsModel(ModelParams()).eval()
    reference, grid, goal, path = _inputs(batch=1)
    with torch.no_grad():
        whole = model(reference, grid, goal, path)
        state, z = model.encode(reference, grid)
        stepwise = []
        for t in range(path.shape[1]):
            out, state = model.decode(state, z, goal, path[:, t:t + 1])
            stepwise.append(out)
    assert torch.allclose(whole, torch.cat(stepwise, dim=1), atol=1e-5)


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(1)
    model = NeuralDubinsModel(ModelParams(hidden=16, feature=8, channels=(4, 4))).eval()
    encoding = EncodingParams(lookahead_ticks=3)
    save_checkpoint(tmp_path / 'm.pt', model, encoding, {'note': 'x'})
    loaded = load_checkpoint(tmp_path / 'm.pt')
    assert loaded.encoding == encoding and loaded.info == {'note': 'x'}
    assert loaded.model.params == model.params
    inputs = _inputs()
    with torch.no_grad():
        assert torch.equal(loaded.model(*inputs), model(*inputs))


@pytest.mark.parametrize('name, config', [(SHIPPED_MODEL, 'sim_paper'), (SHIPPED_SMALL_MODEL, 'robot_small')])
def test_shipped_models_load_are_small_and_were_trained_for_their_configs_car(name, config):
    shipped = importlib.resources.files('nmpcb_planner') / 'models' / name
    assert shipped.is_file()
    assert len(shipped.read_bytes()) < 2 * 1024 * 1024
    checkpoint = load_checkpoint(name)
    assert checkpoint.info['train_instances'] > 0
    assert not checkpoint.model.training
    path = config_path(config)
    assert checkpoint.info['vehicle'] == dataclasses.asdict(config_params(path, VehicleParams, '/**', 'vehicle.'))
    # The config's planner loads this model.
    model_path = config_params(path, PlannerParams, 'neural_dubins_planner', 'planner.').model_path
    assert (model_path or SHIPPED_MODEL) == name


def test_the_numpy_decoder_tick_follows_the_torch_decoder():
    model = load_checkpoint().model
    reference, grid, goal, path = _inputs(batch=1, ticks=12)
    with torch.inference_mode():
        state, z = model.encode(reference, grid)
        expected, _ = model.decode(state, z, goal, path)
    tick = DecoderTick(model)
    tick.condition(z[0].double().numpy(), goal[0].double().numpy())
    carried = (state[0][0, 0].double().numpy(), state[1][0, 0].double().numpy())
    for t in range(path.shape[1]):
        out, carried = tick(carried, path[0, t].double().numpy())
        assert abs(out - expected[0, t].double().numpy()).max() < 1e-5, t
