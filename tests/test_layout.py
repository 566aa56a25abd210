"""The package layout of docs/design.md.

Who may depend on whom, declared in package.xml as imported, and cores that import no rclpy.
"""
import ast
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / 'src'
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').is_file())
# What each package may import of the others (docs/design.md, "Dependencies").
ROBOT = {'nmpcb_common', 'nmpcb_perception', 'nmpcb_planner', 'nmpcb_controller', 'nmpcb_bag'}
ALLOWED = {
    'nmpcb_common': set(),
    'nmpcb_perception': {'nmpcb_common'},
    'nmpcb_planner': {'nmpcb_common'},
    'nmpcb_controller': {'nmpcb_common'},
    'nmpcb_bag': {'nmpcb_common'},
    'nmpcb_sim': {'nmpcb_common'},
    'nmpcb_bringup': ROBOT | {'nmpcb_sim', 'nmpcb_evaluation'},
    'nmpcb_evaluation': set(PACKAGES) - {'nmpcb_evaluation'},
}
# Used by bringup when installed (sim.launch.py, nmpcb demo, nmpcb bench); the robot needs neither.
SOFT = {'nmpcb_bringup': {'nmpcb_sim', 'nmpcb_evaluation'}}
# Modules that are ROS shells: nodes and the helpers they share.
SHELLS = {'nmpcb_common.node', 'nmpcb_common.inputs', 'nmpcb_bag.replay', 'nmpcb_bringup.demo',
          'nmpcb_evaluation.testing', 'nmpcb_evaluation.bench.soak', 'nmpcb_evaluation.bench.graph',
          'nmpcb_evaluation.bench.stops'}


def modules(package: str):
    for path in sorted((SRC / package / package).rglob('*.py')):
        name = '.'.join(path.relative_to(SRC / package).with_suffix('').parts).removesuffix('.__init__')
        yield name, ast.parse(path.read_text())


def imported(tree) -> set:
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return names


def exec_depends(package: str) -> set:
    root = ET.parse(SRC / package / 'package.xml').getroot()
    return {e.text for e in root.iter('exec_depend')}


def test_the_layout_has_the_packages_of_the_design():
    assert set(PACKAGES) == set(ALLOWED)


@pytest.mark.parametrize('package', PACKAGES)
def test_a_package_imports_only_the_packages_it_may_and_declares_them(package):
    used = {name.split('.')[0] for _, tree in modules(package) for name in imported(tree)}
    others = {u for u in used if u.startswith('nmpcb_') and u != package}
    assert others <= ALLOWED[package], f'{package} imports {sorted(others - ALLOWED[package])}'
    declared = {d for d in exec_depends(package) if d.startswith('nmpcb_')}
    assert others - SOFT.get(package, set()) <= declared, f'{package}/package.xml lacks {sorted(others - declared)}'
    assert declared <= ALLOWED[package]


def test_what_the_robot_installs_holds_no_simulator_and_no_benchmarks():
    reach, todo = set(), ['nmpcb_bringup']
    while todo:
        package = todo.pop()
        if package not in reach:
            reach.add(package)
            todo += [d for d in exec_depends(package) if d.startswith('nmpcb_')]
    assert 'nmpcb_sim' not in reach and 'nmpcb_evaluation' not in reach


@pytest.mark.parametrize('package', PACKAGES)
def test_cores_import_no_rclpy(package):
    cores = [name for name, _ in modules(package) if not name.endswith('_node') and name not in SHELLS]
    script = ('import importlib, sys\n'
              f'for name in {cores!r}:\n'
              '    importlib.import_module(name)\n'
              '    assert "rclpy" not in sys.modules, name + " imports rclpy"\n')
    run = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
