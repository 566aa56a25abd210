"""Shared fixtures of the perception tests: the real recordings, loaded once."""
import os

import pytest

from nmpcb_evaluation.recorded import HOKUYO_BAG, SICK_BAG, load_recording, real_lidar_dir


@pytest.fixture(scope='session')
def real_data_dir():
    folder = real_lidar_dir()
    if folder is None:
        # CI always has shared/ beside its clone: there a missing recording is a failure.
        (pytest.fail if os.environ.get('CI') else pytest.skip)(
            'real LiDAR recordings not found (set NMPCB_REAL_LIDAR)')
    return folder


@pytest.fixture(scope='session')
def sick(real_data_dir):
    return load_recording(real_data_dir / SICK_BAG)


@pytest.fixture(scope='session')
def hokuyo(real_data_dir):
    return load_recording(real_data_dir / HOKUYO_BAG)
