"""Constant-velocity Kalman filters (filterpy): one filter, two uses.

`ConstantVelocityFilter` tracks n values and their rates (units and units/s), with the
rates bootstrapped from the first two measurements, as both seeds do. `JointFilter` is
it over an arm's joint angles (rad): the knowledge-based tracking seed's filter, whose
prediction is the next frame's initial estimate and, with its covariance, narrows the
line matching. `DirectionFilter` is it over a target's (azimuth, elevation) (rad) for
the servo tracker: the vehicle's yaw rate, when known, is a control input (turning left
by w moves every azimuth by -w dt), and the azimuth is kept continuous inside the filter
and wrapped on the way out.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from tracking.frames import wrap_angle_rad


class ConstantVelocityFilter:
    """State (values (n,), rates (n,)). control_per_s (n, m), if given, is how fast each
    value moves per unit of the control input (m,) passed to predict."""

    def __init__(
        self,
        values,
        stamp_s: float,
        accel_std: float,
        measurement_std: float,
        control_per_s: np.ndarray | None = None,
    ) -> None:
        q = np.asarray(values, dtype=np.float64).reshape(-1)
        n = len(q)
        self.n = n
        self.control_per_s = None if control_per_s is None else np.asarray(control_per_s, float)
        m = 0 if self.control_per_s is None else self.control_per_s.shape[1]
        self.kf = KalmanFilter(dim_x=2 * n, dim_z=n, dim_u=m)
        self.kf.x = np.concatenate([q, np.zeros(n)])
        self.kf.H = np.hstack([np.eye(n), np.zeros((n, n))])
        self.kf.R = np.eye(n) * measurement_std**2
        self.kf.P = np.diag([measurement_std**2] * n + [1.0] * n)
        self.accel_var = accel_std**2
        self.stamp_s = stamp_s
        self.updates = 1
        self._first = (q.copy(), stamp_s)
        self._dt = -1.0
        self._u = np.zeros(m)

    def predict(self, stamp_s: float, control=None) -> np.ndarray:
        """Predicted values at stamp_s; advances the filter."""
        dt = max(1e-4, stamp_s - self.stamp_s)
        kf = self.kf
        # one frame rate, usually: F, Q and B built once for it (stamps are rounded to
        # microseconds, so "the same dt" is within 10 us)
        if abs(dt - self._dt) > 1e-5:
            self._dt = dt
            n = self.n
            kf.F = np.block([[np.eye(n), dt * np.eye(n)], [np.zeros((n, n)), np.eye(n)]])
            kf.Q = Q_discrete_white_noise(
                dim=2, dt=dt, var=self.accel_var, block_size=n, order_by_dim=False
            )
            if self.control_per_s is not None:
                kf.B = np.vstack([dt * self.control_per_s, np.zeros_like(self.control_per_s)])
        if self.control_per_s is None:
            kf.predict()
        else:
            self._u = np.zeros(len(self._u)) if control is None else np.asarray(control, float)
            kf.predict(u=self._u)
        self.stamp_s = stamp_s
        return self.values

    def update(self, values, weight: float = 1.0) -> None:
        """Fold in measured values (after predict at the same stamp); `weight` < 1 counts
        them as noisier (measurement variance / weight)."""
        q = np.asarray(values, dtype=np.float64).reshape(-1)
        kf = self.kf
        if self.updates == 1:  # bootstrap the rates from the first two frames
            q0, t0 = self._first
            dt = max(1e-4, self.stamp_s - t0)
            rate = (q - q0) / dt
            if self.control_per_s is not None:
                # the measured change holds what the control input moved, which predict
                # already applies: the state's own rate is what is left
                rate = rate - self.control_per_s @ self._u
            kf.x = np.concatenate([q, rate])
            r = np.diag(kf.R)
            kf.P = np.diag(np.concatenate([r, 2 * r / dt**2 + 0.01]))
        else:
            kf.update(q, R=kf.R / weight if weight != 1.0 else None)
        self.updates += 1

    def miss(self) -> None:
        """No (trusted) measurement this frame: hold the values, forget the rates that
        nothing confirms any more."""
        n, kf = self.n, self.kf
        kf.x[n:] = 0.0
        kf.P[n:, n:] = np.eye(n) * max(float(kf.P[n, n]), 1.0)
        kf.P[:n, n:] = kf.P[n:, :n] = 0.0

    @property
    def values(self) -> np.ndarray:
        return self.kf.x[: self.n].copy()

    @property
    def rates(self) -> np.ndarray:
        return self.kf.x[self.n :].copy()

    @property
    def values_cov(self) -> np.ndarray:
        """(n, n) covariance of the values."""
        return self.kf.P[: self.n, : self.n].copy()


class JointFilter(ConstantVelocityFilter):
    """Joint angles and rates (theta_1..n, omega_1..n), rad and rad/s."""

    def __init__(
        self,
        joints_rad,
        stamp_s: float,
        accel_std_rad_s2: float = 3.0,
        measurement_std_rad: float = math.radians(0.5),
    ) -> None:
        super().__init__(joints_rad, stamp_s, accel_std_rad_s2, measurement_std_rad)

    @property
    def joints_rad(self) -> np.ndarray:
        return self.values

    @property
    def rates_rad_s(self) -> np.ndarray:
        return self.rates

    @property
    def joints_cov(self) -> np.ndarray:
        """(n, n) covariance of the angles, rad^2."""
        return self.values_cov


YAW_MOVES_AZIMUTH = np.array([[-1.0], [0.0]])  # turning left at w: azimuths move at -w


class DirectionFilter(ConstantVelocityFilter):
    """(azimuth, elevation, azimuth rate, elevation rate), rad and rad/s."""

    def __init__(
        self,
        azimuth_rad: float,
        elevation_rad: float,
        stamp_s: float,
        accel_std_rad_s2: float = 2.0,
        measurement_std_rad: float = 0.002,
    ) -> None:
        super().__init__(
            (azimuth_rad, elevation_rad),
            stamp_s,
            accel_std_rad_s2,
            measurement_std_rad,
            YAW_MOVES_AZIMUTH,
        )

    def predict(self, stamp_s: float, yaw_rate_rad_s: float | None = None) -> tuple[float, float]:
        """Predicted (azimuth, elevation) at stamp_s; advances the filter."""
        super().predict(stamp_s, (yaw_rate_rad_s or 0.0,))
        return self.direction

    def update(self, azimuth_rad: float, elevation_rad: float) -> None:
        """Fold in a measured direction (after predict at the same stamp)."""
        x0 = float(self.kf.x[0])
        az = x0 + wrap_angle_rad(azimuth_rad - x0)  # continuous
        super().update((az, elevation_rad))

    @property
    def direction(self) -> tuple[float, float]:
        x = self.kf.x
        return wrap_angle_rad(float(x[0])), float(x[1])

    @property
    def rates_rad_s(self) -> tuple[float, float]:
        return float(self.kf.x[2]), float(self.kf.x[3])

    @property
    def std_rad(self) -> float:
        """One-sigma uncertainty of the predicted direction (larger axis)."""
        return math.sqrt(max(self.kf.P[0, 0], self.kf.P[1, 1]))
