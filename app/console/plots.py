"""The console's live plots (uplot): the tracker's residual and correlation against
their loss thresholds, the loop's cycle time, the commanded and measured speed and yaw
rate, over the last PLOT_S seconds of snapshots."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import viser.uplot as uplot

from app.session.snapshot import Snapshot

PLOT_S = 30.0  # seconds shown in the live plots
PLOT_HZ = 2.0  # how often the plots are sent to the pages


class LivePlots:
    """A folder of two plots, fed one snapshot per draw, sent at PLOT_HZ."""

    def __init__(self, gui, rate_hz: float, max_residual: float, min_correlation: float) -> None:
        self.rate_hz = rate_hz
        self._rows: deque = deque(maxlen=int(PLOT_S * rate_hz))
        self._draws = 0
        self._thresholds = (max_residual, min_correlation)
        none = tuple(np.zeros(0) for _ in range(5))
        scales = {"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)}
        with gui.add_folder("Plots", expand_by_default=False):
            self.track_plot = gui.add_uplot(
                none,
                (
                    uplot.Series(label="t (s)"),
                    uplot.Series(label="residual", stroke="#d62728", width=2),
                    uplot.Series(label="max residual", stroke="#d62728", dash=(4, 4)),
                    uplot.Series(label="correlation", stroke="#1f77b4", width=2),
                    uplot.Series(label="min correlation", stroke="#1f77b4", dash=(4, 4)),
                ),
                title="tracker",
                scales=scales,
                aspect=2.0,
            )
            self.loop_plot = gui.add_uplot(
                none,
                (
                    uplot.Series(label="t (s)"),
                    uplot.Series(label="cycle (ms)", stroke="#9467bd", width=2),
                    uplot.Series(label="speed cmd (m/s)", stroke="#2ca02c", width=2),
                    uplot.Series(label="speed (m/s)", stroke="#ff7f0e", width=2),
                    uplot.Series(label="yaw rate cmd (rad/s)", stroke="#8c564b", width=1),
                ),
                title="control loop",
                scales=scales,
                aspect=2.0,
            )

    def draw(self, snap: Snapshot) -> None:
        tr, t = snap.track, snap.telemetry
        nan = math.nan
        self._rows.append(
            (
                snap.stamp_s,
                tr.residual if tr is not None else nan,
                tr.correlation if tr is not None else nan,
                snap.cycle_s * 1e3,
                snap.command.forward_m_s,
                t.forward_m_s if t is not None else nan,
                snap.command.yaw_rate_rad_s,
            )
        )
        # the plots are sent at PLOT_HZ, not at every draw: each update is work for every
        # page's JavaScript, which a software-rendering browser has little of
        self._draws += 1
        if self._draws % max(1, round(self.rate_hz / PLOT_HZ)):
            return
        a = np.array(self._rows, dtype=np.float64)
        max_res, min_corr = self._thresholds
        ones = np.ones(len(a))
        self.track_plot.data = (a[:, 0], a[:, 1], ones * max_res, a[:, 2], ones * min_corr)
        self.loop_plot.data = (a[:, 0], a[:, 3], a[:, 4], a[:, 5], a[:, 6])
