"""Where installed files are: a package's share directory, the source checkout.

An ament_python package runs from one of two places: its source folder (an editable pip
install, as the venv has; package.xml lies beside the Python package) or an install prefix
that ament_index knows (colcon, a ROS install). Both have the same layout below the package's
share directory (config/, launch/), so every lookup goes through `share_directory`.
"""
from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from typing import Optional


def _source_folder(package: str) -> Optional[Path]:
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.origin:
        return None
    folder = Path(spec.origin).resolve().parent.parent
    return folder if (folder / 'package.xml').is_file() else None


def share_directory(package: str) -> Path:
    """Return the package's share directory.

    That is its source folder when it runs from source, else the one ament_index finds (the
    venv's own prefix counts when AMENT_PREFIX_PATH is unset, as the PyPI wheels leave it).
    FileNotFoundError when neither exists.
    """
    source = _source_folder(package)
    if source is not None:
        return source
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    if not os.environ.get('AMENT_PREFIX_PATH'):
        os.environ['AMENT_PREFIX_PATH'] = sys.prefix
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError) as err:
        raise FileNotFoundError(f'package {package!r} is neither in a source checkout nor installed: {err}')


def source_checkout() -> Optional[Path]:
    """Return the root of the nmpcb source checkout these packages run from, or None in an install.

    The root holds src/ and tests/.
    """
    folder = _source_folder('nmpcb_common')
    root = folder.parent.parent if folder is not None else None
    return root if root is not None and (root / 'src').is_dir() and (root / 'tests').is_dir() else None
