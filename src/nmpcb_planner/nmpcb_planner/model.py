"""The Neural Dubins model (paper section III-A) in torch, and its checkpoint format.

* reference path encoder: a single-layer LSTM over the Dubins curve start -> goal; its final
  (h, c) is H;
* obstacle encoder: the 50 x 50 x 1 grid through two convolutional down-sampling modules
  (3 x 3 conv, batch norm, ReLU, 2 x 2 max-pool) and a fully connected compression to Z;
* decoder: a single-layer LSTM started from H that reads, at each tick, [Z, goal, x_t], and a
  fully connected layer that gives the pose `lookahead_ticks` ahead (encoding.py).

At run time the decoder's LSTM state is carried from tick to tick (`DecoderState`), so the
path so far is never re-read.
"""
from __future__ import annotations

import dataclasses
import importlib.resources
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Tuple

import numpy as np
import torch
from torch import nn

from nmpcb_planner.encoding import EncodingParams
from nmpcb_planner.grid import GridParams

POSE_FEATURES = 4        # x, y, cos(theta), sin(theta)
SHIPPED_MODEL = 'neural_dubins.pt'          # for the paper's car (sim_paper.yaml)
SHIPPED_SMALL_MODEL = 'neural_dubins_small.pt'   # for the 1/10 car (robot_small.yaml)

DecoderState = Tuple[torch.Tensor, torch.Tensor]


@dataclass(frozen=True)
class ModelParams:
    hidden: int = 64                 # LSTM hidden size of encoder and decoder
    feature: int = 32                # size of the obstacle feature Z
    channels: Tuple[int, int] = (8, 16)   # output channels of the two down-sampling modules


class NeuralDubinsModel(nn.Module):
    def __init__(self, params: ModelParams = ModelParams(), grid_cells: int = GridParams().cells):
        super().__init__()
        self.params = params
        c1, c2 = params.channels
        self.path_encoder = nn.LSTM(POSE_FEATURES, params.hidden, batch_first=True)
        self.obstacle_encoder = nn.Sequential(
            nn.Conv2d(1, c1, 3, padding=1), nn.BatchNorm2d(c1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(c1, c2, 3, padding=1), nn.BatchNorm2d(c2), nn.ReLU(), nn.MaxPool2d(2),
            nn.Flatten(), nn.Linear(c2 * (grid_cells // 4) ** 2, params.feature), nn.ReLU())
        self.decoder = nn.LSTM(params.feature + 2 * POSE_FEATURES, params.hidden, batch_first=True)
        self.head = nn.Linear(params.hidden, POSE_FEATURES)

    @torch.jit.export
    def encode_path(self, reference: torch.Tensor) -> DecoderState:
        """Encode reference (B, K, 4) -> H, the decoder's first state."""
        _, (h, c) = self.path_encoder(reference)
        return h, c

    @torch.jit.export
    def encode_grid(self, grid: torch.Tensor) -> torch.Tensor:
        """Encode grid (B, cells, cells) -> Z (B, F)."""
        return self.obstacle_encoder(grid.unsqueeze(1))

    def encode(self, reference: torch.Tensor, grid: torch.Tensor) -> Tuple[DecoderState, torch.Tensor]:
        """Encode reference (B, K, 4), grid (B, cells, cells) -> (H as the decoder's first state, Z (B, F))."""
        return self.encode_path(reference), self.encode_grid(grid)

    def decode(self, state: DecoderState, z: torch.Tensor, goal: torch.Tensor,
               path: torch.Tensor) -> Tuple[torch.Tensor, DecoderState]:
        """Run the decoder over path (B, T, 4) from `state`: outputs (B, T, 4) and the state after T ticks."""
        steps = path.shape[1]
        inputs = torch.cat([z[:, None].expand(-1, steps, -1), goal[:, None].expand(-1, steps, -1), path], dim=2)
        out, state = self.decoder(inputs, state)
        return self.head(out), state

    def forward(self, reference, grid, goal, path) -> torch.Tensor:
        state, z = self.encode(reference, grid)
        return self.decode(state, z, goal, path)[0]


class DecoderTick:
    """The decoder (LSTM and head) of a model for one tick at a time, in numpy: the run-time step.

    A tick is two small matrix-vector products, for which torch's per-call overhead is most of
    the cost (measured: ~0.4 ms per tick in torch, ~0.07 ms here). The equations are
    torch.nn.LSTM's (gates i, f, g, o); `condition` folds in the inputs that stay the same
    while the map and the goal do: Z and the goal.
    """

    def __init__(self, model: nn.Module):
        lstm, head = model.decoder, model.head
        self._w_input = lstm.weight_ih_l0.detach().double().numpy()
        self._w_hidden = lstm.weight_hh_l0.detach().double().numpy()
        self._bias = (lstm.bias_ih_l0 + lstm.bias_hh_l0).detach().double().numpy()
        self._w_head = head.weight.detach().double().numpy()
        self._b_head = head.bias.detach().double().numpy()
        self._pose_inputs = POSE_FEATURES   # trailing inputs that change every tick: the pose
        self._conditioned = self._bias

    def condition(self, z: np.ndarray, goal: np.ndarray) -> None:
        """Z (F,) and the goal's features (4,) for the ticks that follow."""
        self._conditioned = self._w_input[:, :-self._pose_inputs] @ np.concatenate([z, goal]) + self._bias

    def __call__(self, state: Tuple[np.ndarray, np.ndarray], pose: np.ndarray):
        """(output (4,), state after the tick) from state (h, c) and the pose's features (4,)."""
        h, c = state
        gates = self._conditioned + self._w_input[:, -self._pose_inputs:] @ pose + self._w_hidden @ h
        i, f, g, o = np.split(gates, 4)
        c = c / (1.0 + np.exp(-f)) + np.tanh(g) / (1.0 + np.exp(-i))
        h = np.tanh(c) / (1.0 + np.exp(-o))
        return self._w_head @ h + self._b_head, (h, c)


def export_torchscript(model: NeuralDubinsModel, path: Optional[Path] = None) -> torch.jit.ScriptModule:
    """Return the network compiled to TorchScript, in eval mode, optionally saved to `path`.

    TorchScript is for the robot: no Python model code on the hot path. The saved file is for
    `torch.jit.load`.
    """
    scripted = torch.jit.script(model.eval())
    if path is not None:
        scripted.save(str(path))
    return scripted


@dataclass
class Checkpoint:
    model: NeuralDubinsModel
    encoding: EncodingParams
    info: dict


def save_checkpoint(path: Path, model: NeuralDubinsModel, encoding: EncodingParams, info: dict,
                    extra: Optional[dict] = None) -> None:
    """Weights, the parameters that built the model and its inputs, and what training knew."""
    payload = {'model_params': dataclasses.asdict(model.params),
               'encoding': dataclasses.asdict(encoding),
               'state_dict': model.state_dict(), 'info': info, **(extra or {})}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix('.tmp')
    torch.save(payload, tmp)
    tmp.replace(path)


def _encoding_from_dict(data: dict) -> EncodingParams:
    data = dict(data)
    data['grid'] = GridParams(**data['grid'])
    return EncodingParams(**data)


def load_checkpoint(path: Optional[Path] = None) -> Checkpoint:
    """Load a checkpoint file.

    A bare file name is one shipped in the package (models/), and None or '' the one shipped for
    the paper's car.
    """
    name = str(path) if path else SHIPPED_MODEL
    if Path(name).name == name and not Path(name).is_file():
        with importlib.resources.as_file(importlib.resources.files('nmpcb_planner') / 'models' / name) as f:
            payload = torch.load(f, map_location='cpu', weights_only=True)
    else:
        payload = torch.load(Path(name), map_location='cpu', weights_only=True)
    params = dict(payload['model_params'])
    params['channels'] = tuple(params['channels'])
    encoding = _encoding_from_dict(payload['encoding'])
    model = NeuralDubinsModel(ModelParams(**params), encoding.grid.cells)
    model.load_state_dict(payload['state_dict'])
    model.eval()
    return Checkpoint(model, encoding, payload.get('info', {}))
