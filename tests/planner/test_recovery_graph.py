"""Deadlock recovery in the real-time graph: the five processes of `nmpcb demo` on constructed deadlocks.

The in-process tests of test_recovery.py, here with perception, the nodes and the simulator in
real time: the goal behind a wall too wide to pass, its ends bent towards the car; and the goal
inside a closed box, given up once the car has been round it.
"""
from dataclasses import replace

import numpy as np
import pytest

from nmpcb_bag.check import load_run, true_track
from nmpcb_bringup.demo import GraphRun, run_scenario
from nmpcb_bringup.graph import GraphChoice
from nmpcb_common.config import config_path
from nmpcb_controller.controller import MpcParams
from nmpcb_evaluation.bench.graph import own_domain
from nmpcb_evaluation.testing import BENT_WALL, BOX, deadlock_scenario


def _run(tmp_path, scenario) -> dict:
    choice = GraphChoice(config=config_path('sim_paper'), planner='neural_dubins', controller='mdd1',
                         record_dir=tmp_path / 'bag')
    with own_domain() as domain:
        return run_scenario(GraphRun(choice, scenario, tmp_path, domain_id=domain, quiet=True, plots=False))


@pytest.mark.slow
def test_in_the_graph_the_car_backs_out_of_a_wall_too_wide_and_reaches_the_goal_round_it(tmp_path):
    summary = _run(tmp_path, deadlock_scenario(BENT_WALL, 'wide_wall'))
    assert summary['outcome'] == 'goal_reached', (tmp_path / 'graph.log').read_text()[-3000:]
    assert summary['check']['passed'], summary['check']['failures']
    track = true_track(load_run(tmp_path / 'bag'))          # t, x, y, yaw, v
    assert np.min(track[:, 4]) < -0.3                       # it backed out
    assert np.max(np.abs(track[:, 2])) > 8.0                 # round the wall's end
    assert summary['min_clearance_m'] >= MpcParams().clearance_margin - 0.05


@pytest.mark.slow
def test_in_the_graph_a_boxed_goal_is_given_up_with_the_car_still(tmp_path):
    # Given up once the route search has seen every side: 68 and 86 s into two graph runs, 38 s in process.
    summary = _run(tmp_path, replace(deadlock_scenario(BOX, 'boxed_goal'), time_limit=150.0))
    assert summary['outcome'] == 'goal_unreachable', (tmp_path / 'graph.log').read_text()[-3000:]
    track = true_track(load_run(tmp_path / 'bag'))
    assert abs(track[-1, 4]) < 0.05
    assert summary['min_clearance_m'] >= MpcParams().clearance_margin - 0.05
