import pytest
import torch

from nmpcb_planner.encoding import EncodingParams
from nmpcb_planner.model import ModelParams, NeuralDubinsModel, save_checkpoint


@pytest.fixture
def untrained_model(tmp_path):
    """Return a checkpoint of a freshly initialised model: the planner's mechanics without training."""
    torch.manual_seed(0)
    path = tmp_path / 'untrained.pt'
    save_checkpoint(path, NeuralDubinsModel(ModelParams()).eval(), EncodingParams(), {})
    return path
