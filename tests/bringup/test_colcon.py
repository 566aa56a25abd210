"""The robot's install path: `colcon build` of the workspace, then an installed executable."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from nmpcb_bringup.launcher import ros_environment

REPO = Path(__file__).resolve().parents[2]
VENV_BIN = Path(sys.executable).parent
PACKAGES = sorted(p.name for p in (REPO / 'src').iterdir() if (p / 'package.xml').is_file())


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    colcon = shutil.which('colcon', path=str(VENV_BIN))
    assert colcon, 'colcon is part of the test environment (requirements.txt)'
    ws = tmp_path_factory.mktemp('ws')
    shutil.copytree(REPO / 'src', ws / 'src', symlinks=False,
                    ignore=shutil.ignore_patterns('*.egg-info', '__pycache__'))
    result = subprocess.run([colcon, 'build', '--event-handlers', 'console_direct-'], cwd=ws,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return ws


def test_every_package_installs_its_marker_manifest_and_executables(workspace):
    install = workspace / 'install'
    for pkg in PACKAGES:
        assert (install / pkg / 'share' / 'ament_index' / 'resource_index' / 'packages' / pkg).is_file()
        assert (install / pkg / 'share' / pkg / 'package.xml').is_file()
    assert len(PACKAGES) == 8
    assert (install / 'nmpcb_sim' / 'lib' / 'nmpcb_sim' / 'ackermann_sim').is_file()
    assert (install / 'nmpcb_bag' / 'lib' / 'nmpcb_bag' / 'mcap_recorder').is_file()
    assert (install / 'nmpcb_controller' / 'lib' / 'nmpcb_controller' / 'ackermann_adapter').is_file()
    assert (install / 'nmpcb_bringup' / 'lib' / 'nmpcb_bringup' / 'nmpcb').is_file()
    assert (install / 'nmpcb_bringup' / 'share' / 'nmpcb_bringup' / 'config' / 'sim_paper.yaml').is_file()
    assert list((install / 'nmpcb_sim' / 'lib').glob('python3*/site-packages/nmpcb_sim/scenarios/default.yaml'))


def test_installed_simulator_runs_from_the_sourced_workspace(workspace, ros_domain):
    install = workspace / 'install'
    exe = install / 'nmpcb_sim' / 'lib' / 'nmpcb_sim' / 'ackermann_sim'
    params = install / 'nmpcb_bringup' / 'share' / 'nmpcb_bringup' / 'config' / 'sim_paper.yaml'
    script = (f'. {install}/setup.bash && '
              f'python -c "import nmpcb_sim, sys; print(nmpcb_sim.__file__)" && '
              f'timeout -s INT 6 {exe} --ros-args --params-file {params} -r __node:=ackermann_sim; true')
    env = ros_environment(domain_id=ros_domain)
    env['PATH'] = f'{VENV_BIN}:{env["PATH"]}'
    result = subprocess.run(['bash', '-c', script], env=env, capture_output=True, text=True, timeout=60)
    out = result.stdout + result.stderr
    assert str(install) in out.splitlines()[0], out   # the installed copy, not the source tree
    assert "scenario 'default': 5 obstacles" in out, out
    assert 'Traceback' not in out, out
