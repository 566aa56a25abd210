"""Training of the Neural Dubins model.

Adam, MSE, held-out test loss, early stopping, resumable checkpoints, a progress line, a
loss-curve PNG.

The run folder holds `last.pt` (model, optimiser, history: what a rerun continues from),
`best.pt` (the best test loss so far), `loss.png` and `summary.json`.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
import torch

from nmpcb_common.progress import progress
from nmpcb_common.vehicle import VehicleParams
from nmpcb_planner.dataset import load_split
from nmpcb_planner.encoding import EncodingParams, training_example
from nmpcb_planner.model import ModelParams, NeuralDubinsModel, load_checkpoint, save_checkpoint


@dataclass(frozen=True)
class TrainParams:
    epochs: int = 60
    batch_size: int = 32               # the paper's
    learning_rate: float = 1e-3        # the paper's (Adam)
    patience: int = 8                  # early stopping: epochs without a better test loss
    threads: int = 1                   # torch CPU threads (more only help on an idle machine)
    limit: int = 0                     # at most this many instances per split (0: all)
    seed: int = 0
    # The decoder reads the expert's path during training but the car's at run time; a smooth
    # random offset on the path it reads (labels unchanged) teaches it to steer back.
    noise_position: float = 0.01       # std of the offset, scene units
    noise_heading: float = 0.05        # std of the heading offset [rad]
    noise_smoothing: float = 0.2       # per-tick blend factor of the offset's low-pass filter
    model: ModelParams = field(default_factory=ModelParams)
    encoding: EncodingParams = field(default_factory=EncodingParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)


class Examples:
    """A split as padded tensors.

    reference (N, K, 4), grid (N, C, C), goal (N, 4), path and targets (N, T, 4), mask (N, T),
    length (N,), scene length D (N,) in metres.
    """

    def __init__(self, items: List[dict], lengths_m: List[float]):
        t_max = max(len(item['path']) for item in items)
        n = len(items)
        self.reference = torch.from_numpy(np.stack([i['reference'] for i in items]))
        self.grid = torch.from_numpy(np.stack([i['grid'] for i in items]))
        self.goal = torch.from_numpy(np.stack([i['goal'] for i in items]))
        self.path = torch.zeros(n, t_max, 4)
        self.targets = torch.zeros(n, t_max, 4)
        self.length = torch.tensor([len(i['path']) for i in items])
        for k, item in enumerate(items):
            self.path[k, :len(item['path'])] = torch.from_numpy(item['path'])
            self.targets[k, :len(item['path'])] = torch.from_numpy(item['targets'])
        self.mask = torch.arange(t_max)[None, :] < self.length[:, None]
        self.scene_length = torch.tensor(lengths_m, dtype=torch.float32)

    def __len__(self) -> int:
        return len(self.length)

    def batch(self, index: torch.Tensor) -> Dict[str, torch.Tensor]:
        t = int(self.length[index].max())
        return {'reference': self.reference[index], 'grid': self.grid[index], 'goal': self.goal[index],
                'path': self.path[index, :t], 'targets': self.targets[index, :t], 'mask': self.mask[index, :t],
                'scene_length': self.scene_length[index]}


def load_examples(data: Path, split: str, params: TrainParams) -> Examples:
    items, lengths = [], []
    for scenario, trajectory in load_split(data, split):
        items.append(training_example(scenario, trajectory, params.vehicle.min_turning_radius, params.encoding))
        lengths.append(float(np.hypot(*(scenario.goal[:2] - scenario.start[:2]))))
        if params.limit and len(items) >= params.limit:
            break
    if not items:
        raise FileNotFoundError(f'no {split} instances under {data}/{split}; run `nmpcb dataset` first')
    return Examples(items, lengths)


def perturb(batch: Dict[str, torch.Tensor], params: TrainParams, generator: torch.Generator) -> Dict[str, torch.Tensor]:
    """Return the batch with a smooth random offset on the path the decoder reads.

    The labels are re-expressed from the offset pose (positions) and kept (headings).
    """
    path = batch['path']
    b, t, _ = path.shape
    white = torch.randn(b, t, 3, generator=generator)
    offset = torch.zeros(b, t, 3)
    alpha = params.noise_smoothing
    # The filter's stationary std is sqrt(alpha / (2 - alpha)) of its input's; scale it back.
    gain = float(np.sqrt((2 - alpha) / alpha))
    state = white[:, 0] * gain * alpha
    for k in range(t):
        state = (1 - alpha) * state + alpha * gain * white[:, k]
        offset[:, k] = state
    offset[..., :2] *= params.noise_position
    offset[..., 2] *= params.noise_heading
    heading = torch.atan2(path[..., 3], path[..., 2]) + offset[..., 2]
    noisy = torch.stack([path[..., 0] + offset[..., 0], path[..., 1] + offset[..., 1],
                         torch.cos(heading), torch.sin(heading)], dim=2)
    targets = batch['targets'].clone()
    targets[..., :2] -= offset[..., :2] / params.encoding.lookahead
    return {**batch, 'path': noisy, 'targets': targets}


def masked_mse(prediction: torch.Tensor, targets: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    error = ((prediction - targets) ** 2).sum(dim=2)
    return (error * mask).sum() / (mask.sum() * prediction.shape[2])


def evaluate(model: NeuralDubinsModel, examples: Examples, params: TrainParams) -> Dict[str, float]:
    """Test loss, mean target position error and mean heading error, over every tick.

    The position error is in metres (at each instance's own scale), the heading error in
    degrees.
    """
    model.eval()
    total, weight, position, heading = 0.0, 0, 0.0, 0.0
    with torch.no_grad():
        for index in torch.arange(len(examples)).split(256):
            b = examples.batch(index)
            out = model(b['reference'], b['grid'], b['goal'], b['path'])
            n = int(b['mask'].sum())
            total += float(masked_mse(out, b['targets'], b['mask'])) * n
            weight += n
            metres = params.encoding.lookahead * b['scene_length'][:, None]
            position += float((torch.linalg.norm(out[..., :2] - b['targets'][..., :2], dim=2)
                               * metres)[b['mask']].sum())
            angle = torch.atan2(out[..., 3], out[..., 2]) - torch.atan2(b['targets'][..., 3], b['targets'][..., 2])
            heading += float(torch.atan2(torch.sin(angle), torch.cos(angle)).abs()[b['mask']].sum())
    return {'loss': total / weight, 'position_error_m': position / weight,
            'heading_error_deg': float(np.degrees(heading / weight))}


def plot_losses(history: List[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    epochs = [h['epoch'] for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogy(epochs, [h['train_loss'] for h in history], label='train')
    ax.semilogy(epochs, [h['test_loss'] for h in history], label='test (held out)')
    ax.set_xlabel('epoch')
    ax.set_ylabel('MSE (normalised)')
    ax.set_title('Neural Dubins model')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def train(data: Path, out: Path, params: TrainParams = TrainParams(), resume: bool = True,
          ship: Optional[Path] = None) -> dict:
    torch.set_num_threads(params.threads)
    torch.manual_seed(params.seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    train_set = load_examples(data, 'train', params)
    test_set = load_examples(data, 'test', params)
    model = NeuralDubinsModel(params.model, params.encoding.grid.cells)
    optimiser = torch.optim.Adam(model.parameters(), lr=params.learning_rate)
    history: List[dict] = []
    best = {'test_loss': float('inf'), 'epoch': 0}
    generator = torch.Generator().manual_seed(params.seed)
    last = out / 'last.pt'
    if resume and last.exists():
        state = torch.load(last, map_location='cpu', weights_only=True)
        model.load_state_dict(state['state_dict'])
        optimiser.load_state_dict(state['optimiser'])
        history, best = state['history'], state['best']
        generator.set_state(state['generator'])
    info_base = {'train_instances': len(train_set), 'test_instances': len(test_set),
                 'train_params': {k: v for k, v in dataclasses.asdict(params).items() if k != 'vehicle'},
                 'vehicle': dataclasses.asdict(params.vehicle)}
    batches = (len(train_set) + params.batch_size - 1) // params.batch_size
    for epoch in range(len(history) + 1, params.epochs + 1):
        if epoch - best['epoch'] > params.patience and best['epoch'] > 0:
            break
        model.train()
        order = torch.randperm(len(train_set), generator=generator)
        running, epoch_started = 0.0, time.monotonic()
        for i, index in enumerate(order.split(params.batch_size), 1):
            batch = perturb(train_set.batch(index), params, generator)
            loss = masked_mse(model(batch['reference'], batch['grid'], batch['goal'], batch['path']),
                              batch['targets'], batch['mask'])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            running += loss.item()
            if i % 20 == 0 or i == batches:
                progress(i, batches, epoch_started, f'epoch {epoch}  train loss {running / i:.5f}')
        metrics = evaluate(model, test_set, params)
        history.append({'epoch': epoch, 'train_loss': running / batches, 'test_loss': metrics['loss'],
                        'position_error_m': metrics['position_error_m'],
                        'heading_error_deg': metrics['heading_error_deg'],
                        'seconds': time.monotonic() - epoch_started})
        print(f'\nepoch {epoch}: train {running / batches:.5f}  test {metrics["loss"]:.5f}  '
              f'target error {metrics["position_error_m"]:.3f} m / {metrics["heading_error_deg"]:.2f} deg',
              flush=True)
        if metrics['loss'] < best['test_loss']:
            best = {'test_loss': metrics['loss'], 'epoch': epoch, **metrics}
            save_checkpoint(out / 'best.pt', model, params.encoding, {**info_base, 'best': best})
        save_checkpoint(last, model, params.encoding, info_base,
                        {'optimiser': optimiser.state_dict(), 'history': history, 'best': best,
                         'generator': generator.get_state()})
        plot_losses(history, out / 'loss.png')
    summary = {**info_base, 'epochs': len(history), 'best': best,
               'seconds': time.monotonic() - started}
    del summary['train_params']
    (out / 'summary.json').write_text(json.dumps({**summary, 'history': history}, indent=2))
    if ship is not None:
        best_model = load_checkpoint(out / 'best.pt')
        save_checkpoint(ship, best_model.model, best_model.encoding,
                        {**best_model.info, 'epochs_run': len(history)})
    return summary
