"""Constant-velocity Kalman prediction of a target's direction (filterpy).

State (azimuth, elevation, azimuth rate, elevation rate) in rad and rad/s, the same
filter the knowledge-based tracking seed uses. The vehicle's yaw rate, when known, is a
control input: turning left by w moves every azimuth by -w dt. The azimuth is kept
continuous inside the filter and wrapped on the way out.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from tracking.omnicam import wrap_angle


class DirectionFilter:
    def __init__(
        self,
        azimuth_rad: float,
        elevation_rad: float,
        stamp_s: float,
        accel_std_rad_s2: float = 2.0,
        measurement_std_rad: float = 0.002,
    ) -> None:
        self.kf = KalmanFilter(dim_x=4, dim_z=2, dim_u=1)
        self.kf.x = np.array([azimuth_rad, elevation_rad, 0.0, 0.0])
        self.kf.H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
        self.kf.R = np.eye(2) * measurement_std_rad**2
        self.kf.P = np.diag([measurement_std_rad**2] * 2 + [1.0, 1.0])
        self.accel_var = accel_std_rad_s2**2
        self.stamp_s = stamp_s
        self._dt = -1.0
        self._yaw_rate = 0.0
        self.updates = 1
        self._first = (azimuth_rad, elevation_rad, stamp_s)

    def predict(self, stamp_s: float, yaw_rate_rad_s: float | None = None) -> tuple[float, float]:
        """Predicted (azimuth, elevation) at stamp_s; advances the filter."""
        dt = max(1e-4, stamp_s - self.stamp_s)
        kf = self.kf
        if dt != self._dt:  # frames usually come at one rate: build F, Q, B once for it
            self._dt = dt
            kf.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1.0]])
            kf.Q = Q_discrete_white_noise(
                dim=2, dt=dt, var=self.accel_var, block_size=2, order_by_dim=False
            )
            kf.B = np.array([[-dt], [0.0], [0.0], [0.0]])
        self._yaw_rate = yaw_rate_rad_s or 0.0
        kf.predict(u=np.array([self._yaw_rate]))
        self.stamp_s = stamp_s
        return self.direction

    def update(self, azimuth_rad: float, elevation_rad: float) -> None:
        """Fold in a measured direction (after predict at the same stamp)."""
        kf = self.kf
        az = kf.x[0] + float(wrap_angle(azimuth_rad - kf.x[0]))  # continuous azimuth
        if self.updates == 1:  # bootstrap the rates from the first two frames
            a0, e0, t0 = self._first
            dt = max(1e-4, self.stamp_s - t0)
            # the measured change holds the vehicle's own turn, which the control input
            # already applies: the target's rate is what is left
            rate = (az - a0) / dt + self._yaw_rate
            kf.x = np.array([az, elevation_rad, rate, (elevation_rad - e0) / dt])
            kf.P = np.diag(
                [
                    kf.R[0, 0],
                    kf.R[1, 1],
                    2 * kf.R[0, 0] / dt**2 + 0.01,
                    2 * kf.R[1, 1] / dt**2 + 0.01,
                ]
            )
        else:
            kf.update(np.array([az, elevation_rad]))
        self.updates += 1

    def miss(self) -> None:
        """No measurement this frame: stop extrapolating a rate nothing confirms any more."""
        kf = self.kf
        kf.x[2:] = 0.0
        kf.P[2:, 2:] = np.eye(2) * max(kf.P[2, 2], 1.0)
        kf.P[:2, 2:] = kf.P[2:, :2] = 0.0

    @property
    def direction(self) -> tuple[float, float]:
        return float(wrap_angle(self.kf.x[0])), float(self.kf.x[1])

    @property
    def rates_rad_s(self) -> tuple[float, float]:
        return float(self.kf.x[2]), float(self.kf.x[3])

    @property
    def std_rad(self) -> float:
        """One-sigma uncertainty of the predicted direction (larger axis)."""
        return math.sqrt(max(self.kf.P[0, 0], self.kf.P[1, 1]))


class JointFilter:
    """Constant-velocity Kalman filter over joint angles and rates (theta_1..n,
    omega_1..n) in rad and rad/s: the knowledge-based tracking seed's filter. The rates
    are bootstrapped from the first two measurements; the prediction is the next frame's
    initial estimate and, with its covariance, narrows the line matching."""

    def __init__(
        self,
        joints_rad,
        stamp_s: float,
        accel_std_rad_s2: float = 3.0,
        measurement_std_rad: float = math.radians(0.5),
    ) -> None:
        q = np.asarray(joints_rad, dtype=np.float64).reshape(-1)
        n = len(q)
        self.n = n
        self.kf = KalmanFilter(dim_x=2 * n, dim_z=n)
        self.kf.x = np.concatenate([q, np.zeros(n)])
        self.kf.H = np.hstack([np.eye(n), np.zeros((n, n))])
        self.kf.R = np.eye(n) * measurement_std_rad**2
        self.kf.P = np.diag([measurement_std_rad**2] * n + [1.0] * n)
        self.accel_var = accel_std_rad_s2**2
        self.stamp_s = stamp_s
        self.updates = 1
        self._first = (q.copy(), stamp_s)
        self._dt = -1.0

    def predict(self, stamp_s: float) -> np.ndarray:
        """Predicted joint angles (rad) at stamp_s; advances the filter."""
        dt = max(1e-4, stamp_s - self.stamp_s)
        kf = self.kf
        if dt != self._dt:  # one frame rate, usually: F and Q built once for it
            self._dt = dt
            n = self.n
            kf.F = np.block([[np.eye(n), dt * np.eye(n)], [np.zeros((n, n)), np.eye(n)]])
            kf.Q = Q_discrete_white_noise(
                dim=2, dt=dt, var=self.accel_var, block_size=n, order_by_dim=False
            )
        kf.predict()
        self.stamp_s = stamp_s
        return self.joints_rad

    def update(self, joints_rad) -> None:
        """Fold in measured joint angles (after predict at the same stamp)."""
        q = np.asarray(joints_rad, dtype=np.float64).reshape(-1)
        kf = self.kf
        if self.updates == 1:  # bootstrap the rates from the first two frames
            q0, t0 = self._first
            dt = max(1e-4, self.stamp_s - t0)
            kf.x = np.concatenate([q, (q - q0) / dt])
            r = kf.R[0, 0]
            kf.P = np.diag([r] * self.n + [2 * r / dt**2 + 0.01] * self.n)
        else:
            kf.update(q)
        self.updates += 1

    def miss(self) -> None:
        """No trusted measurement this frame: hold the angles, forget the rates."""
        n, kf = self.n, self.kf
        kf.x[n:] = 0.0
        kf.P[n:, n:] = np.eye(n) * max(float(kf.P[n, n]), 1.0)
        kf.P[:n, n:] = kf.P[n:, :n] = 0.0

    @property
    def joints_rad(self) -> np.ndarray:
        return self.kf.x[: self.n].copy()

    @property
    def rates_rad_s(self) -> np.ndarray:
        return self.kf.x[self.n :].copy()

    @property
    def joints_cov(self) -> np.ndarray:
        """(n, n) covariance of the angles, rad^2."""
        return self.kf.P[: self.n, : self.n].copy()
