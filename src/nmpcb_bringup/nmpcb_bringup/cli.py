"""The `nmpcb` command: one entry point for the demo, the robot graph, bags, data and benchmarks."""
from __future__ import annotations

import argparse
import importlib
import inspect
import json
import os
import sys
from pathlib import Path

VIEW_HELP = 'serve the topics to Foxglove (live_view: ws://127.0.0.1:8765, layout docs/foxglove/nmpcb.json)'

BENCHES = {
    'sim': 'nmpcb_evaluation.bench.sim',
    'controller': 'nmpcb_evaluation.bench.controller',
    'perception': 'nmpcb_evaluation.bench.perception',
    'planner': 'nmpcb_evaluation.bench.planner',
    'tables': 'nmpcb_evaluation.bench.tables',
    'graph': 'nmpcb_evaluation.bench.graph',
    'soak': 'nmpcb_evaluation.bench.soak',
    'stops': 'nmpcb_evaluation.bench.stops',
}


def _cmd_test(args: argparse.Namespace) -> int:
    import pytest

    from nmpcb_common.paths import source_checkout
    root = source_checkout()
    if root is None:
        print('nmpcb test: the suite runs from a source checkout (its tests/ folder); this is an install',
              file=sys.stderr)
        return 2
    return pytest.main(['-c', str(root / 'pytest.ini'), str(root / 'tests'), *args.pytest_args])


def _cmd_demo(args: argparse.Namespace) -> int:
    from nmpcb_bringup.demo import run_graph
    return run_graph(args, with_sim=True)


def _cmd_robot(args: argparse.Namespace) -> int:
    from nmpcb_bringup.demo import run_graph
    return run_graph(args, with_sim=False)


def _cmd_record(args: argparse.Namespace) -> int:
    from nmpcb_bag.recorder_node import record, record_arguments
    return record(record_arguments(args.output or '', args.topics, args.exclude or '',
                                   args.compression, args.max_bag_size, args.max_bag_duration))


def _cmd_replay(args: argparse.Namespace) -> int:
    from nmpcb_bag.reader import BagError
    from nmpcb_bag.replay import main as replay_main
    from nmpcb_bag.replay import replay_arguments
    try:
        kwargs = replay_arguments(args.bag, args.rate, args.start_offset, args.topics, args.remap,
                                  args.loop, args.clock)
    except BagError as err:
        print(f'nmpcb replay: {err}', file=sys.stderr)
        return 2
    if not args.view:
        return replay_main([], kwargs)
    # The live view in a process of its own beside the replay, as in `nmpcb demo --view`.
    from nmpcb_bringup.graph import LIVE_VIEW, MODULES
    from nmpcb_bringup.launcher import NodeSpec, ProcessGroup
    from nmpcb_common.config import config_path
    try:
        config = config_path(args.config)
    except FileNotFoundError as err:
        print(f'nmpcb replay: {err}', file=sys.stderr)
        return 2
    with ProcessGroup() as group:
        group.start(NodeSpec(LIVE_VIEW, MODULES[LIVE_VIEW], config))
        return replay_main([], kwargs)


def _cmd_check(args: argparse.Namespace) -> int:
    from nmpcb_bag.check import CheckLimits, run_check, summary_lines, vehicle_from_config
    from nmpcb_bag.reader import BagError
    from nmpcb_common.config import config_path
    bag = Path(args.bag)
    out = Path(args.out) if args.out else (bag if bag.is_dir() else bag.parent) / 'check'
    try:
        vehicle = vehicle_from_config(config_path(args.config))
        limits = CheckLimits(goal_tolerance=args.goal_tolerance, control_rate=args.control_rate,
                             watchdog=args.watchdog, min_clearance=args.min_clearance)
        result, code = run_check(bag, vehicle, out, limits, plots=not args.no_plots)
    except (BagError, FileNotFoundError, ValueError) as err:
        print(f'nmpcb check: {err}', file=sys.stderr)
        return 2
    print('\n'.join(summary_lines(result)))
    print(f'wrote {out}/check.json' + (' and plots' if not args.no_plots else ''), file=sys.stderr)
    return code


def _cmd_params(args: argparse.Namespace) -> int:
    from nmpcb_bringup.parameters import NODE_MODULES, report
    from nmpcb_common.config import config_path, profile_path
    unknown_nodes = sorted(set(args.node or []) - set(NODE_MODULES))
    if unknown_nodes:
        print(f'nmpcb params: no node {unknown_nodes[0]!r}; nodes: {", ".join(NODE_MODULES)}', file=sys.stderr)
        return 2
    try:
        lines, unknown = report(config_path(args.config), args.node,
                                profile_path(args.profile) if args.profile else None)
    except FileNotFoundError as err:
        print(f'nmpcb params: {err}', file=sys.stderr)
        return 2
    print('\n'.join(lines))
    return 1 if unknown else 0


def _cores(text: str) -> list:
    try:
        return [int(c) for c in text.split(',') if c.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'cores are a comma-separated list of numbers, got {text!r}')


def _seed(text: str) -> int:
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f'a seed is a number from 0, got {text!r}')
    return int(text)


def _print_rows(rows: list) -> None:
    for row in rows:
        print('  '.join(f'{k}={v:.3f}' if isinstance(v, float) else f'{k}={v}' for k, v in row.items()))


def _cmd_bench(args: argparse.Namespace) -> int:
    try:
        module = importlib.import_module(BENCHES[args.which])
    except ModuleNotFoundError as err:
        print(f'nmpcb bench {args.which}: not available in this install ({err.name} missing)', file=sys.stderr)
        return 2
    extra = {name: value for name, value in (('minutes', args.minutes), ('perception', args.perception),
                                             ('journal', args.journal), ('config', args.config),
                                             ('scale', args.scale), ('pairs', args.pairs),
                                             ('scenarios', args.runs), ('first_seed', args.first_seed),
                                             ('families', args.families),
                                             ('cores', args.cores), ('profile', args.profile),
                                             ('cluster', args.cluster), ('keep_failed', args.keep_failed))
             if value}
    unsupported = [name for name in extra if name not in inspect.signature(module.run_bench).parameters]
    if unsupported:
        print(f'nmpcb bench {args.which}: --{unsupported[0]} does not apply to this benchmark', file=sys.stderr)
        return 2
    if args.profile:
        from nmpcb_common.config import profile_path
        try:
            profile_path(args.profile)
        except FileNotFoundError as err:
            print(f'nmpcb bench {args.which}: {err}', file=sys.stderr)
            return 2
    from nmpcb_bringup.launcher import interrupted_by_signals
    try:
        with interrupted_by_signals():
            rows = module.run_bench(quick=args.quick, **extra)
    except KeyboardInterrupt:
        kept = f'; the finished runs are in {args.journal}, a rerun with it resumes' if args.journal else ''
        print(f'nmpcb bench {args.which}: interrupted{kept}', file=sys.stderr)
        return 130
    _print_rows(rows)
    if hasattr(module, 'markdown'):
        print(module.markdown(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
        print(f'wrote {args.json}', file=sys.stderr)
    return 0


def _graph_arguments(parser: argparse.ArgumentParser, config: str) -> None:
    parser.add_argument('--config', default=config, help='config name (sim_paper, robot_small) or YAML path')
    from nmpcb_bringup.graph import CONTROLLERS, PLANNERS
    parser.add_argument('--planner', default='neural_dubins', choices=list(PLANNERS))
    parser.add_argument('--controller', default='mdd1', choices=list(CONTROLLERS))
    parser.add_argument('--out', help='output folder (default: runs/<date>)')
    parser.add_argument('--no-record', action='store_true', help='do not record an MCAP bag')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--view', action='store_true',
                        help=VIEW_HELP)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='nmpcb', description=__doc__)
    sub = parser.add_subparsers(dest='command', required=True)

    test = sub.add_parser('test', help='run the whole test suite (pytest); extra args go to pytest')
    test.set_defaults(func=_cmd_test)

    demo = sub.add_parser('demo', help='the full stack and the simulator on a scenario, to the goal')
    _graph_arguments(demo, 'sim_paper')
    demo.add_argument('--scenario', default='default',
                      help="embedded name, YAML path, or 'square'/'line' (generated with --seed)")
    demo.add_argument('--ground-truth', action='store_true',
                      help='feed the sim\'s true obstacles instead of perception')
    demo.add_argument('--profile', help="the simulator's perturbations laid over the config: a name in "
                                        'config/profiles/ (realistic, harsh) or a YAML path (default: none)')
    demo.set_defaults(func=_cmd_demo, ackermann_adapter=False)

    robot = sub.add_parser('robot', help='the stack without the simulator, for real drivers')
    _graph_arguments(robot, 'robot_small')
    robot.add_argument('--ackermann-adapter', action='store_true',
                       help='also start ackermann_adapter: cmd_vel -> drive (AckermannDriveStamped) for such drivers')
    robot.set_defaults(func=_cmd_robot, ground_truth=False, profile=None)

    record = sub.add_parser('record', help='record topics to an MCAP bag folder until Ctrl-C')
    record.add_argument('topics', nargs='*', help='topics to record (default: all)')
    record.add_argument('-o', '--output', help='bag folder (default: rosbag2_<date>-<time>)')
    record.add_argument('--exclude', metavar='RE', help='do not record topics matching RE')
    record.add_argument('--compression', default='none', choices=['none', 'zstd', 'lz4'])
    record.add_argument('--max-bag-size', type=int, default=0, metavar='BYTES',
                        help='split files at this size (0: never)')
    record.add_argument('--max-bag-duration', type=float, metavar='S',
                        help='split files after this many seconds (0: never; default: a file every 5 minutes, '
                             "which keeps the recorder's memory flat)")
    record.set_defaults(func=_cmd_record)

    replay = sub.add_parser('replay', help='publish a recorded bag onto the graph')
    replay.add_argument('bag', help='bag folder or .mcap file')
    replay.add_argument('--rate', type=float, default=1.0, help='speed factor')
    replay.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                        help='skip the first S seconds')
    replay.add_argument('--topics', nargs='+', help='play only these topics (give BAG first)')
    replay.add_argument('--remap', nargs='+', default=[], metavar='FROM:=TO',
                        help='publish topic FROM as TO')
    replay.add_argument('--loop', action='store_true')
    replay.add_argument('--clock', action='store_true', help='publish the bag time on /clock')
    replay.add_argument('--view', action='store_true',
                        help=VIEW_HELP)
    replay.add_argument('--config', default='sim_paper',
                        help="with --view: the config of live_view's port and the car whose footprint it draws")
    replay.set_defaults(func=_cmd_replay)

    check = sub.add_parser('check', help='check a recorded run offline (exit code 1 when a check fails)')
    check.add_argument('bag', help='bag folder or .mcap file')
    check.add_argument('--config', default='sim_paper', help='config whose vehicle block describes the car')
    check.add_argument('--out', help='where check.json and the plots go (default: BAG/check)')
    check.add_argument('--goal-tolerance', type=float, default=1.0, help='m')
    check.add_argument('--control-rate', type=float, default=10.0, help='Hz the controller should run at')
    check.add_argument('--watchdog', type=float, default=0.2,
                       help="s: the driver's watchdog; where the bag has no stop count of the driver's own, "
                            'command gaps longer than this fail')
    check.add_argument('--min-clearance', type=float, default=0.0, help='m of clearance required')
    check.add_argument('--no-plots', action='store_true')
    check.set_defaults(func=_cmd_check)

    params = sub.add_parser('params', help="every node's parameters: value in the config, unit, meaning "
                                           '(exit code 1 when the config has keys no node declares)')
    params.add_argument('config', nargs='?', default='sim_paper', help='config name or YAML path')
    params.add_argument('--node', nargs='+', help='only these nodes')
    params.add_argument('--profile', help="the simulator's perturbations laid over the config (config/profiles/: "
                                          'realistic, harsh; or a YAML path), as demo --profile runs them')
    params.set_defaults(func=_cmd_params)

    from nmpcb_bringup.dataset_cli import add_arguments
    dataset = sub.add_parser('dataset', help='generate expert data for the planner network (resumable)')
    train = sub.add_parser('train', help='train the planner network (resumable)')
    add_arguments(dataset, train)

    bench = sub.add_parser('bench', help='benchmarks: the paper\'s tables and each part\'s speed')
    bench.add_argument('which', choices=sorted(BENCHES))
    bench.add_argument('--quick', action='store_true', help='a CI-sized run')
    bench.add_argument('--json', help='write the rows as JSON to this file')
    bench.add_argument('--minutes', type=float, help='soak: how long to run (default 30)')
    bench.add_argument('--perception', action='store_true',
                       help='tables: obstacles through simulated scans and the perception core, not known')
    bench.add_argument('--journal',
                       help='controller, tables, graph, stops: JSONL of finished runs; a rerun with it resumes')
    bench.add_argument('--config', help='tables, graph: the car and node settings of this config (default sim_paper)')
    bench.add_argument('--scale', type=float, help='tables: world scale of the generated scenarios (default 1)')
    bench.add_argument('--pairs', nargs='+', metavar='PLANNER+CONTROLLER', help='tables, graph: only these pairs')
    bench.add_argument('--runs', type=int,
                       help='controller, tables, graph: scenarios of each kind (default 20, 50, 50); '
                            'stops: start/stop cycles (default 50)')
    bench.add_argument('--first-seed', type=_seed, metavar='N',
                       help='tables, graph: the --runs seeds of each family start at N (default 0), '
                            'for seeds nobody has looked at or a sweep split in parts')
    bench.add_argument('--families', nargs='+', metavar='FAMILY',
                       help='tables, graph: scenario families (square line line_large dense gap trap reverse_start, '
                            'with walkers: crossing square_dynamic; default: tables square line, graph all static)')
    bench.add_argument('--cores', type=_cores, metavar='LIST',
                       help='graph: pin every node to these cores, e.g. 0 or 0,1')
    bench.add_argument('--profile', help="tables, graph: the simulator's perturbations laid over the config "
                                         '(config/profiles/: realistic, harsh; default: none)')
    bench.add_argument('--keep-failed', metavar='DIR',
                       help='graph: keep the folder of each run that did not succeed (bag, node logs, check) '
                            'under DIR, on the machine that ran it')
    bench.add_argument('--cluster', metavar='ADDRESS',
                       help="tables, graph: run the jobs on the Dask cluster whose scheduler is at ADDRESS "
                            '(tcp://host:8786; README: sweeps on a cluster), journalled here')
    bench.set_defaults(func=_cmd_bench)
    return parser


def main(argv=None) -> int:
    # Every subcommand that talks ROS (record, replay, the demo's monitor) stays on loopback
    # and off the default domain unless the user chose otherwise.
    from nmpcb_bringup.launcher import ros_environment
    os.environ.update({k: v for k, v in ros_environment().items() if k.startswith('ROS_')})
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if args.command == 'test':
        args.pytest_args = extra   # every option after `test` is pytest's
    elif extra:
        parser.error(f'unrecognized arguments: {" ".join(extra)}')
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
