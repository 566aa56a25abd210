"""Deadlock recovery in the real-time graph: the five processes of `nmpcb demo` on a constructed deadlock.

The goal lies behind a wall too wide to pass, its ends bent towards the car (the in-process
test of test_recovery.py, here with perception, the nodes and the simulator in real time).
"""
import numpy as np
import pytest

from nmpcb_bag.check import load_run, true_track
from nmpcb_bringup.demo import GraphRun, run_scenario
from nmpcb_bringup.graph import GraphChoice
from nmpcb_common.config import config_path
from nmpcb_controller.controller import MpcParams
from nmpcb_evaluation.bench.graph import own_domain
from nmpcb_evaluation.testing import BENT_WALL, deadlock_scenario


@pytest.mark.slow
def test_in_the_graph_the_car_backs_out_of_a_wall_too_wide_and_reaches_the_goal_round_it(tmp_path):
    choice = GraphChoice(config=config_path('sim_paper'), planner='neural_dubins', controller='mdd1',
                         record_dir=tmp_path / 'bag')
    with own_domain() as domain:
        summary = run_scenario(GraphRun(choice, deadlock_scenario(BENT_WALL, 'wide_wall'), tmp_path,
                                        domain_id=domain, quiet=True, plots=False))
    assert summary['outcome'] == 'goal_reached', (tmp_path / 'graph.log').read_text()[-3000:]
    assert summary['check']['passed'], summary['check']['failures']
    track = true_track(load_run(tmp_path / 'bag'))          # t, x, y, yaw, v
    assert np.min(track[:, 4]) < -0.3                       # it backed out
    assert np.max(np.abs(track[:, 2])) > 8.0                 # round the wall's end
    assert summary['min_clearance_m'] >= MpcParams().clearance_margin - 0.05
