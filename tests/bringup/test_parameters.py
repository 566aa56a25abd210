"""One way to document a parameter (param(default, unit, doc)), and what is built on it.

Every node's parameters are listed from it by `nmpcb params`, and config files set every one
of them.
"""
import re
import subprocess
import sys

import pytest
import rclpy

from nmpcb_bringup.parameters import NODE_MODULES, config_rows, node_parameters, report
from nmpcb_common.config import config_path, node_section, profile_path

CONFIGS = ['sim_paper', 'robot_small']
# SI units and their derived forms the parameters use ('' for none: counts, flags, names, ratios).
UNITS = {'', 'm', 's', 'Hz', 'rad', 'm/s', 'm/s^2', 'rad/s', 'B', '1/m', '1/m^2', '1/rad^2', 's^2/m^2', 's^4/m^2',
         'm, m, rad'}


@pytest.mark.parametrize('node', list(NODE_MODULES))
def test_every_parameter_of_every_node_has_a_unit_and_a_meaning(node):
    infos = node_parameters(node)
    assert infos
    for info in infos:
        assert info.unit in UNITS, f'{node}: {info.name} has unit {info.unit!r}'
        assert len(info.doc) > 8, f'{node}: {info.name} says too little: {info.doc!r}'
    assert len({i.name for i in infos}) == len(infos)


@pytest.mark.parametrize('config', CONFIGS)
def test_each_config_sets_every_parameter_and_nothing_else(config):
    rows, unknown = config_rows(config_path(config))
    assert unknown == []
    assert [f'{r.node}: {r.info.name}' for r in rows if not r.given] == []


@pytest.mark.parametrize('config', CONFIGS)
def test_each_parameter_line_of_a_config_has_a_comment(config):
    for line in config_path(config).read_text().splitlines():
        if re.match(r'^\s{4}[a-z_.]+:', line):
            assert '#' in line, f'{config}: no comment on {line.strip()!r}'


def test_a_typo_in_a_config_is_found(tmp_path):
    text = config_path('sim_paper').read_text().replace('    horizon: 11', '    horizn: 11')
    (tmp_path / 'typo.yaml').write_text(text)
    lines, unknown = report(tmp_path / 'typo.yaml')
    assert unknown == ['mpc_controller: horizn']
    assert 'mpc_controller: horizn' in '\n'.join(lines)


def test_the_params_command_prints_values_units_and_meanings(tmp_path):
    run = subprocess.run([sys.executable, '-m', 'nmpcb_bringup.cli', 'params', 'robot_small',
                          '--node', 'mpc_controller'],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    line = next(line for line in run.stdout.splitlines() if line.strip().startswith('clearance_margin'))
    assert '[m]' in line and 'obstacles' in line
    assert 'ackermann_sim' not in run.stdout
    bad = tmp_path / 'bad.yaml'
    bad.write_text('mpc_controller:\n  ros__parameters:\n    horizn: 11\n')
    typo = subprocess.run([sys.executable, '-m', 'nmpcb_bringup.cli', 'params', str(bad)],
                          capture_output=True, text=True, timeout=120)
    assert typo.returncode == 1 and 'mpc_controller: horizn' in typo.stdout


def test_a_declared_ros_parameter_carries_the_unit_and_meaning():
    from nmpcb_perception.perception_node import PerceptionNode
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = PerceptionNode(context=context)
        descriptor = node.describe_parameter('persistence_radius')
        assert descriptor.description.endswith('[m]') and 'forgotten' in descriptor.description
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('profile', ['realistic', 'harsh'])
def test_a_profile_laid_over_a_config_shows_its_values_and_sets_only_known_keys(profile):
    rows, unknown = config_rows(config_path('sim_paper'), ['ackermann_sim'], profile_path(profile))
    assert unknown == []
    given = node_section(profile_path(profile), 'ackermann_sim')
    profiled = {r.info.name: r.value for r in rows if r.profiled}
    assert profiled == given
    lines, _ = report(config_path('sim_paper'), ['ackermann_sim'], profile_path(profile))
    latency = next(line for line in lines if line.strip().startswith('perturbation.command_latency'))
    assert '(profile)' in latency and str(given['perturbation.command_latency']) in latency
