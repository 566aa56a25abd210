"""The car's speed response, identified from what it was told and what it did.

`cmd_vel`'s contract is a speed the driver tracks within the acceleration limit. A real car does
so after a dead time (the bus, the driver, the ESC) and behind a first-order lag (its speed
loop), and its odometry reports the speed scaled by its wheel-radius error. `identify` fits the
three to a run's commands (their send stamps) and odometry, as a user would from a bag of their
own car: each odometry sample starts a prediction of the next `horizon` seconds under the
commands, and the dead time and time constant whose predictions come nearest the odometry win
(a grid search; the model's integration is that of the simulator's `lagged_accel`).

Pure numpy; no ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

# Integration step of the predictions [s].
STEP = 0.005
# A setpoint held this long and this close, faster than STEADY_MIN_SPEED, measures the scale.
STEADY_TIME = 1.0
STEADY_TOLERANCE = 0.02
STEADY_MIN_SPEED = 0.5
# A prediction error counts at most this much [m/s]: a run's end (a contact, the world left, the
# watchdog) the commands do not explain must not pull the fit.
OUTLIER = 0.2


@dataclass(frozen=True)
class SpeedResponse:
    """The fitted response; `dead_time` and `time_constant` in s, `rms` in m/s."""

    dead_time: float
    time_constant: float
    odometry_scale: float
    rms: float
    samples: int

    def as_dict(self) -> dict:
        return {'dead_time_s': self.dead_time, 'time_constant_s': self.time_constant,
                'odometry_scale': self.odometry_scale, 'rms_mps': self.rms, 'samples': self.samples}


def odometry_scale(cmd_t: np.ndarray, cmd_v: np.ndarray, odom_t: np.ndarray, odom_v: np.ndarray) -> float:
    """Return the odometry's speed over the setpoint where one was held STEADY_TIME (1.0 without any)."""
    ratios = []
    for i in range(len(cmd_t)):
        # The first command of a run of steady ones, and how long the run lasted.
        j = i
        while j + 1 < len(cmd_t) and abs(cmd_v[j + 1] - cmd_v[i]) <= STEADY_TOLERANCE * abs(cmd_v[i]):
            j += 1
        if abs(cmd_v[i]) < STEADY_MIN_SPEED or cmd_t[j] - cmd_t[i] < STEADY_TIME:
            continue
        # Its second half, where the car has followed.
        settled = (odom_t >= (cmd_t[i] + cmd_t[j]) / 2) & (odom_t <= cmd_t[j])
        ratios.extend(odom_v[settled] / cmd_v[i])
    return float(np.median(ratios)) if ratios else 1.0


def prediction_errors(cmd_t: np.ndarray, cmd_v: np.ndarray, start_t: np.ndarray, start_v: np.ndarray,
                      target_start: np.ndarray, target_step: np.ndarray, target_v: np.ndarray,
                      dead_times: np.ndarray, time_constants: np.ndarray, max_accel: float) -> np.ndarray:
    """Return the summed squared errors (C,) of each candidate's predictions, each error within OUTLIER.

    A candidate is (dead time, time constant): the car follows the command sent a dead time
    before, behind the lag, within max_accel; a time constant of 0 tracks at the limit. Each
    start (A,) is predicted every STEP; target k is speed target_v[k] after target_step[k] + 1
    steps from start target_start[k].
    """
    speed = np.broadcast_to(np.asarray(start_v, float), (len(dead_times), len(start_t))).copy()
    reached = np.where(time_constants > 0, -np.expm1(-STEP / np.maximum(time_constants, 1e-12)), 1.0)[:, None]
    sse = np.zeros(len(dead_times))
    order = np.argsort(target_step, kind='stable')
    bounds = np.searchsorted(target_step[order], np.arange(int(target_step.max()) + 2))
    for s in range(int(target_step.max()) + 1):
        t = start_t[None, :] + s * STEP - dead_times[:, None]
        command = np.searchsorted(cmd_t, t, side='right') - 1
        setpoint = np.where(command >= 0, cmd_v[np.maximum(command, 0)], 0.0)
        speed += np.clip((setpoint - speed) * reached, -max_accel * STEP, max_accel * STEP)
        due = order[bounds[s]:bounds[s + 1]]
        if len(due):
            error = np.minimum(np.abs(speed[:, target_start[due]] - target_v[due]), OUTLIER)
            sse += np.einsum('cn,cn->c', error, error)
    return sse


def identify(cmd_t, cmd_v, odom_t, odom_v, max_accel: float, max_dead_time: float = 0.3,
             max_time_constant: float = 0.6, horizon: float = 0.5, anchor_spacing: float = 0.25,
             min_change: float = 1.0) -> Optional[SpeedResponse]:
    """Return the SpeedResponse that explains the odometry best; None without enough to tell.

    Times in s on one clock (the commands' send stamps), speeds in m/s. Only odometry while
    commands come (none older than max_dead_time plus 0.2 s) is used. "Enough" is setpoints
    that changed by `min_change` in all, so that a dead time shows. The search is coarse (20 ms,
    50 ms), then fine (10 ms) around the coarse best.
    """
    cmd_t, cmd_v = np.asarray(cmd_t, float), np.asarray(cmd_v, float)
    odom_t, odom_v = np.asarray(odom_t, float), np.asarray(odom_v, float)
    if len(cmd_t) < 2 or len(odom_t) < 2 or np.abs(np.diff(cmd_v)).sum() < min_change:
        return None
    scale = odometry_scale(cmd_t, cmd_v, odom_t, odom_v)
    true_v = odom_v / scale
    # Starts where every candidate has a command in force and commands keep coming.
    usable = np.flatnonzero((odom_t >= cmd_t[0] + max_dead_time) & (odom_t + horizon <= cmd_t[-1] + 0.2))
    if len(usable) < 2:
        return None
    anchors = usable[np.unique(np.floor((odom_t[usable] - odom_t[usable[0]]) / anchor_spacing),
                               return_index=True)[1]]
    # The odometry within each start's horizon, against the prediction at its time.
    later = odom_t[None, :] - odom_t[anchors][:, None]                      # (A, N)
    a_idx, n_idx = np.nonzero((later > 0) & (later <= horizon))
    steps = np.maximum(np.round(later[a_idx, n_idx] / STEP).astype(int) - 1, 0)

    def best_of(dead_times, time_constants):
        pairs = np.array([(d, tc) for d in dead_times for tc in time_constants])
        sse = prediction_errors(cmd_t, cmd_v, odom_t[anchors], true_v[anchors], a_idx, steps, true_v[n_idx],
                                pairs[:, 0], pairs[:, 1], max_accel)
        best = int(np.argmin(sse))
        return pairs[best], sse[best]

    (dead, lag), _ = best_of(np.arange(0.0, max_dead_time + 1e-9, 0.02), np.arange(0.0, max_time_constant + 1e-9, 0.05))
    fine = np.arange(-0.02, 0.021, 0.01)
    (dead, lag), sse = best_of(np.clip(dead + fine, 0.0, max_dead_time),
                               np.unique(np.clip(lag + np.arange(-0.05, 0.051, 0.01), 0.0, max_time_constant)))
    return SpeedResponse(dead_time=round(float(dead), 3), time_constant=round(float(lag), 3), odometry_scale=scale,
                         rms=float(math.sqrt(sse / len(n_idx)) * scale), samples=int(len(n_idx)))
