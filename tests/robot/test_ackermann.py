"""cmd_vel <-> Ackermann drive conversion and the adapter's watchdog (pure core), and the node.

The adapter node's behaviour is tested where ackermann_msgs is missing.
"""
import importlib.util
import math
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest
import yaml

from nmpcb_bringup.launcher import ros_environment
from nmpcb_common.vehicle import CommandRejected, VehicleParams
from nmpcb_controller.ackermann import CommandWatchdog, DriveCommand, to_drive, to_twist

REPO = Path(__file__).resolve().parents[2]
CAR = VehicleParams(wheelbase=0.26, length=0.45, width=0.30, rear_overhang=0.095,
                    min_speed=-0.5, max_speed=1.5, max_steer=0.45, max_accel=1.5)


def test_steering_is_the_bicycle_model_angle_for_the_yaw_rate():
    # A 1 m radius left turn at 1 m/s: omega = 1 rad/s, delta = atan(L / R).
    drive = to_drive(CAR, 1.0, 1.0)
    assert drive.speed == 1.0
    assert drive.steering_angle == pytest.approx(math.atan(0.26))
    assert to_drive(CAR, 1.0, -1.0).steering_angle == pytest.approx(-math.atan(0.26))


@pytest.mark.parametrize('speed', [-0.5, -0.1, 0.05, 0.5, 1.5])
@pytest.mark.parametrize('steer', [-0.45, -0.2, 0.0, 0.1, 0.44])
def test_drive_to_twist_and_back_is_the_identity_within_the_steering_limit(speed, steer):
    twist = to_twist(CAR, DriveCommand(speed, steer))
    assert twist[0] == speed
    assert to_drive(CAR, *twist).steering_angle == pytest.approx(steer, abs=1e-12)


@pytest.mark.parametrize('speed,yaw_rate', [(1.0, 0.3), (-0.4, 0.5), (0.2, -0.3), (1.5, 0.0)])
def test_twist_to_drive_and_back_keeps_speed_and_yaw_rate(speed, yaw_rate):
    assert to_twist(CAR, to_drive(CAR, speed, yaw_rate)) == pytest.approx((speed, yaw_rate))


def test_reversing_turns_the_wheels_the_other_way_for_the_same_yaw_rate():
    assert to_drive(CAR, -0.4, 0.5).steering_angle < 0 < to_drive(CAR, 0.4, 0.5).steering_angle


def test_yaw_rate_beyond_the_steering_limit_is_clipped_to_it():
    drive = to_drive(CAR, 0.5, 10.0)
    assert drive.steering_angle == CAR.max_steer
    assert to_twist(CAR, drive)[1] == pytest.approx(0.5 * math.tan(CAR.max_steer) / CAR.wheelbase)


def test_standstill_holds_the_previous_steering():
    assert to_drive(CAR, 0.0, 0.0, previous_steering=0.3).steering_angle == 0.3
    assert to_drive(CAR, 0.0, 5.0, previous_steering=0.9).steering_angle == CAR.max_steer


def test_watchdog_passes_fresh_commands_and_stops_the_car_after_the_timeout():
    dog = CommandWatchdog(CAR, timeout=0.2)
    assert dog.output(0.0) == DriveCommand(0.0, 0.0) and dog.stopped
    command = dog.command(1.0, 1.0, now=1.0)
    assert dog.output(1.19) == command and not dog.stopped
    stopped = dog.output(1.21)
    assert stopped == DriveCommand(0.0, command.steering_angle)   # zero speed, wheels kept
    assert dog.stopped and dog.stops == 1
    dog.output(1.5)
    assert dog.stops == 1                                          # one stop, counted once
    assert dog.command(0.5, 0.0, now=2.0) == dog.output(2.1) == DriveCommand(0.5, 0.0)


def test_watchdog_holds_the_steering_through_a_commanded_stop():
    dog = CommandWatchdog(CAR, timeout=0.2)
    turning = dog.command(0.5, 1.0, now=0.0)
    assert dog.command(0.0, 0.0, now=0.1).steering_angle == turning.steering_angle


def test_watchdog_clips_speeds_to_the_car_and_rejects_non_finite_commands():
    dog = CommandWatchdog(CAR, timeout=0.2)
    assert dog.command(3.0, 0.0, now=0.0).speed == CAR.max_speed
    assert dog.command(-2.0, 0.0, now=0.05).speed == CAR.min_speed
    assert dog.clipped == 2
    for bad in ((math.nan, 0.0), (1.0, math.inf)):
        with pytest.raises(CommandRejected):
            dog.command(*bad, now=0.1)
    assert dog.output(0.26) == DriveCommand(0.0, 0.0)   # the rejected ones did not refresh it
    with pytest.raises(ValueError):
        CommandWatchdog(CAR, timeout=0.0)


def test_adapter_parameter_section_names_exactly_the_adapter_parameters():
    from nmpcb_controller.ackermann_adapter_node import AdapterParams
    section = yaml.safe_load((REPO / 'config' / 'robot_small.yaml').read_text())['ackermann_adapter']
    values = section['ros__parameters']
    assert set(values) == {f.name for f in fields(AdapterParams)}
    assert AdapterParams(**values) == AdapterParams()    # the file states the defaults
    with pytest.raises(ValueError):
        AdapterParams(publish_rate=4.0)                  # slower than the 0.2 s watchdog


@pytest.mark.skipif(importlib.util.find_spec('ackermann_msgs') is not None,
                    reason='ackermann_msgs is installed here')
def test_adapter_node_exits_with_a_clear_message_without_ackermann_msgs(ros_domain):
    result = subprocess.run([sys.executable, '-m', 'nmpcb_controller.ackermann_adapter_node'],
                            env=ros_environment(domain_id=ros_domain), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert 'ackermann_msgs is not installed' in result.stderr
    assert 'ros-jazzy-ackermann-msgs' in result.stderr
    assert 'Traceback' not in result.stderr
