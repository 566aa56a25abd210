import json
from argparse import Namespace

import numpy as np

from nmpcb_bringup.dataset_cli import run_dataset, run_train
from nmpcb_planner.dataset import load_split
from nmpcb_planner.model import load_checkpoint


def test_dataset_and_training_end_to_end(tmp_path, capsys):
    """For the small car in its 1/5 worlds, as the model shipped for robot_small.yaml is made."""
    data = tmp_path / 'data'
    dataset_args = Namespace(out=str(data), train=4, test=2, shard_size=2, workers=1, line_every=4,
                             polygon_fraction=0.5, config='robot_small', scale=0.2, cluster=None)
    assert run_dataset(dataset_args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['attempted'] == 6 and summary['kept'] >= 4
    instances = list(load_split(data, 'train'))
    assert instances and all(trajectory.shape[1] == 3 for _, trajectory in instances)
    for scenario, trajectory in instances:
        x0, y0, x1, y1 = scenario.bounds
        assert max(x1 - x0, y1 - y0) < 15.0          # 1/5 of the paper's ~60 m worlds
        assert np.hypot(*(trajectory[-1, :2] - scenario.goal[:2])) <= scenario.goal_tolerance
    # A rerun finds every shard done.
    assert run_dataset(dataset_args) == 0
    assert json.loads(capsys.readouterr().out)['shards'] == 0

    ship = tmp_path / 'ship.pt'
    train_args = Namespace(data=str(data), out=str(tmp_path / 'run'), epochs=2, batch_size=32, lr=1e-3,
                           patience=5, hidden=16, threads=1, limit=0, ship=str(ship), fresh=False,
                           config='robot_small')
    assert run_train(train_args) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result['epochs'] == 2 and result['best']['test_loss'] > 0
    assert (tmp_path / 'run' / 'loss.png').is_file()
    # Resuming a finished run trains no further epochs.
    train_args.epochs = 3
    assert run_train(train_args) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])['epochs'] == 3
    model = load_checkpoint(ship)
    assert model.info['train_instances'] == len(instances)
    assert model.info['vehicle']['wheelbase'] == 0.26          # robot_small's car
