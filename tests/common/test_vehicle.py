import numpy as np
import pytest

from nmpcb_common.geometry import ConvexPolygon
from nmpcb_common.vehicle import VehicleParams, bicycle_step


def test_constant_steer_follows_the_closed_form_circle():
    car = VehicleParams()
    v, delta, dt = 2.0, 0.3, 1e-4
    radius = car.wheelbase / np.tan(delta)
    state = np.array([0.0, 0.0, v, 0.0])
    duration = 5.0
    for _ in range(int(duration / dt)):
        state = bicycle_step(state, 0.0, delta, dt, car.wheelbase)
    phi = v * duration / radius
    expected = [radius * np.sin(phi), radius * (1 - np.cos(phi))]
    assert np.allclose(state[:2], expected, atol=2e-3)
    assert state[3] == pytest.approx(phi, abs=1e-6)


def test_footprint_is_the_rectangle_around_the_rear_axle():
    car = VehicleParams(length=4.0, width=2.0, rear_overhang=1.0, wheelbase=2.5)
    fp = car.footprint(0.0, 0.0, 0.0)
    assert isinstance(fp, ConvexPolygon)
    assert np.allclose(sorted(fp.vertices[:, 0]), [-1, -1, 3, 3])
    assert np.allclose(sorted(fp.vertices[:, 1]), [-1, -1, 1, 1])
    assert car.footprint_radius == pytest.approx(np.hypot(3, 1))


def test_steering_from_yaw_rate_is_clipped_and_held_at_standstill():
    car = VehicleParams()
    assert car.steering_for(2.0, car.yaw_rate_for(2.0, 0.2)) == pytest.approx(0.2)
    assert car.steering_for(1.0, 100.0) == pytest.approx(car.max_steer)
    assert car.steering_for(0.0, 1.0, previous=0.1) == pytest.approx(0.1)


def test_invalid_vehicle_is_refused():
    with pytest.raises(ValueError):
        VehicleParams(wheelbase=0.0)
    with pytest.raises(ValueError):
        VehicleParams(min_speed=1.0)
