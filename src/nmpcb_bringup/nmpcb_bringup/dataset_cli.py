"""`nmpcb dataset` and `nmpcb train`: expert data and training of the Neural Dubins model.

    nmpcb dataset --out data/planner --train 12000 --test 3000
    nmpcb train --data data/planner --out data/planner/run --epochs 60
    nmpcb dataset --config robot_small --scale 0.2 --out data/planner_small   # the small car's


Both are resumable: `dataset` skips shards already on disk (a larger --train adds shards),
`train` continues from the run folder's last checkpoint.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DEFAULT_DATA = 'data/planner'


def add_arguments(dataset_parser: argparse.ArgumentParser, train_parser: argparse.ArgumentParser) -> None:
    from nmpcb_evaluation.expert_data import DatasetParams
    d = DatasetParams()
    dataset_parser.add_argument('--out', default=DEFAULT_DATA, help='data folder (shards go under train/ and test/)')
    dataset_parser.add_argument('--train', type=int, default=d.train, help='training instances to attempt')
    dataset_parser.add_argument('--test', type=int, default=d.test, help='test instances to attempt')
    dataset_parser.add_argument('--shard-size', type=int, default=d.shard_size)
    dataset_parser.add_argument('--workers', type=int, default=d.workers, help='parallel processes')
    dataset_parser.add_argument('--cluster', metavar='ADDRESS',
                                help="a Dask scheduler's address (tcp://host:8786): its workers make the shards, "
                                     'written here (README: sweeps on a cluster)')
    dataset_parser.add_argument('--line-every', type=int, default=d.line_every,
                                help='every n-th seed is a line instance, the rest squares')
    dataset_parser.add_argument('--polygon-fraction', type=float, default=d.polygon_fraction,
                                help='share of polygon obstacles (the rest circles)')
    dataset_parser.add_argument('--config', default='sim_paper',
                                help="the car (vehicle.*) and the expert's speed (planner.reference_speed) "
                                     "of this config")
    dataset_parser.add_argument('--scale', type=float, default=d.scale,
                                help="world size against the paper's; the expert's lengths scale with it")
    dataset_parser.set_defaults(func=run_dataset)

    # Training defaults come from TrainParams in run_train: importing it here would load torch
    # whenever the `nmpcb` parser is built.
    train_parser.add_argument('--data', default=DEFAULT_DATA, help='data folder made by `nmpcb dataset`')
    train_parser.add_argument('--out', default=None, help='run folder (default: <data>/run)')
    train_parser.add_argument('--epochs', type=int, help='most epochs (default 60)')
    train_parser.add_argument('--batch-size', type=int, help='default 32, the paper\'s')
    train_parser.add_argument('--lr', type=float, help='Adam learning rate (default 1e-3, the paper\'s)')
    train_parser.add_argument('--patience', type=int,
                              help='stop after this many epochs without a better test loss (default 8)')
    train_parser.add_argument('--hidden', type=int, help='LSTM hidden size (default 64)')
    train_parser.add_argument('--threads', type=int, help='torch CPU threads (default 1)')
    train_parser.add_argument('--limit', type=int, default=0, help='use at most this many instances per split')
    train_parser.add_argument('--ship', default=None,
                              help='also write the best model to this .pt path (the packaged model)')
    train_parser.add_argument('--fresh', action='store_true', help='ignore an existing checkpoint')
    train_parser.add_argument('--config', default='sim_paper',
                              help="the car (vehicle.*) whose turning radius the reference encoding uses")
    train_parser.set_defaults(func=run_train)


def _vehicle(config: str):
    from nmpcb_common.config import config_params, config_path
    from nmpcb_common.vehicle import VehicleParams
    return config_params(config_path(config), VehicleParams, '/**', 'vehicle.')


def run_dataset(args: argparse.Namespace) -> int:
    from nmpcb_common.config import config_params, config_path
    from nmpcb_evaluation.expert import ExpertParams
    from nmpcb_evaluation.expert_data import DatasetParams, generate
    from nmpcb_planner.planner import PlannerParams
    speed = config_params(config_path(args.config), PlannerParams, 'neural_dubins_planner', 'planner.').reference_speed
    params = DatasetParams(train=args.train, test=args.test, shard_size=args.shard_size, workers=args.workers,
                           line_every=args.line_every, polygon_fraction=args.polygon_fraction, scale=args.scale,
                           vehicle=_vehicle(args.config), expert=ExpertParams().scaled(args.scale, speed))
    from nmpcb_bringup.launcher import interrupted_by_signals
    try:
        with interrupted_by_signals():
            summary = generate(Path(args.out), params, cluster=args.cluster)
    except KeyboardInterrupt:
        print('interrupted: finished shards are kept; rerun to continue', file=sys.stderr)
        return 130
    print(json.dumps(summary))
    return 0


def run_train(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from nmpcb_planner.model import ModelParams
    from nmpcb_planner.training import TrainParams, train
    given = {'epochs': args.epochs, 'batch_size': args.batch_size, 'learning_rate': args.lr,
             'patience': args.patience, 'threads': args.threads}
    params = TrainParams(limit=args.limit, vehicle=_vehicle(args.config),
                         **{k: v for k, v in given.items() if v is not None})
    if args.hidden is not None:
        params = replace(params, model=replace(ModelParams(), hidden=args.hidden))
    out = Path(args.out) if args.out else Path(args.data) / 'run'
    try:
        summary = train(Path(args.data), out, params, resume=not args.fresh,
                        ship=Path(args.ship) if args.ship else None)
    except KeyboardInterrupt:
        print('interrupted: rerun to continue from the last checkpoint', file=sys.stderr)
        return 130
    print(json.dumps(summary))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='nmpcb')
    sub = parser.add_subparsers(dest='command', required=True)
    add_arguments(sub.add_parser('dataset', help='expert data for the planner network'),
                  sub.add_parser('train', help='train the planner network'))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
