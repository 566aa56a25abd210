"""Every package and the tests stay clean under `ruff check` (ruff.toml: pycodestyle, pyflakes, isort, pep257)."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_check_reports_nothing():
    ruff = Path(sys.executable).parent / 'ruff'
    run = subprocess.run([str(ruff), 'check', 'src', 'tests'], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
