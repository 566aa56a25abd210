"""Deadlock recovery in the real-time graph: the five processes of `nmpcb demo` on constructed deadlocks.

The in-process tests of test_recovery.py, here with perception, the nodes and the simulator in
real time: the goal behind a wall too wide to pass, its ends bent towards the car; and the goal
inside a closed box, given up once the car has been round it. The two graphs run at once, each
in a process and a ROS domain of its own (as `bench graph --cluster` runs graphs on a machine):
the suite waits for the longer one only.
"""
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np
import pytest

from nmpcb_bag.check import load_run, true_track
from nmpcb_bringup.demo import GraphRun, run_scenario
from nmpcb_bringup.graph import GraphChoice
from nmpcb_bringup.launcher import own_domain
from nmpcb_common.config import config_path
from nmpcb_controller.controller import MpcParams
from nmpcb_evaluation.testing import BENT_WALL, BOX, deadlock_scenario


def _run(folder, scenario) -> dict:
    choice = GraphChoice(config=config_path('sim_paper'), planner='neural_dubins', controller='mdd1',
                         record_dir=folder / 'bag')
    with own_domain() as domain:
        return run_scenario(GraphRun(choice, scenario, folder, domain_id=domain, quiet=True, plots=False))


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """Start both deadlock worlds' graph runs; yield each one's folder and the future of its summary."""
    worlds = {'wide_wall': deadlock_scenario(BENT_WALL, 'wide_wall'),
              # Given up once the route search has seen every side: 50-86 s into graph runs, 38 s in process.
              'boxed_goal': replace(deadlock_scenario(BOX, 'boxed_goal'), time_limit=150.0)}
    with ProcessPoolExecutor(len(worlds), mp_context=multiprocessing.get_context('spawn')) as pool:
        folders = {name: tmp_path_factory.mktemp(name) for name in worlds}
        yield {name: (folders[name], pool.submit(_run, folders[name], world)) for name, world in worlds.items()}


def _summary(runs, name):
    folder, future = runs[name]
    return folder, future.result(timeout=300)


@pytest.mark.slow
def test_in_the_graph_the_car_backs_out_of_a_wall_too_wide_and_reaches_the_goal_round_it(runs):
    folder, summary = _summary(runs, 'wide_wall')
    assert summary['outcome'] == 'goal_reached', (folder / 'graph.log').read_text()[-3000:]
    assert summary['check']['passed'], summary['check']['failures']
    track = true_track(load_run(folder / 'bag'))            # t, x, y, yaw, v
    assert np.min(track[:, 4]) < -0.3                       # it backed out
    assert np.max(np.abs(track[:, 2])) > 8.0                 # round the wall's end
    assert summary['min_clearance_m'] >= MpcParams().clearance_margin - 0.05


@pytest.mark.slow
def test_in_the_graph_a_boxed_goal_is_given_up_with_the_car_still(runs):
    folder, summary = _summary(runs, 'boxed_goal')
    assert summary['outcome'] == 'goal_unreachable', (folder / 'graph.log').read_text()[-3000:]
    track = true_track(load_run(folder / 'bag'))
    assert abs(track[-1, 4]) < 0.05
    assert summary['min_clearance_m'] >= MpcParams().clearance_margin - 0.05
