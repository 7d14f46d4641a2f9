"""What the console draws over its images and writes in its status, from a snapshot
alone: the tracked box and the search region, the waypoints where they are seen now,
and the status lines. Pure functions on RGB images (drawn in place) and snapshots."""

from __future__ import annotations

import math

import cv2
import numpy as np

from app.session.snapshot import SessionInfo, Snapshot
from tracking.frames import direction_to_ray
from tracking.views import Panorama, VirtualView

STATE_COLOURS = {
    "tracking": (0, 220, 0),
    "recovering": (255, 200, 0),
    "wide search": (255, 120, 0),
    "lost": (255, 40, 40),
}
WAYPOINT_COLOUR = (30, 90, 255)


def draw_track(pano: np.ndarray, view_img: np.ndarray, panorama: Panorama, snap: Snapshot) -> None:
    """The designated box on the panorama (unless the seam splits it), and in the view the
    box and the search region."""
    track = snap.track
    if track is None:
        return
    colour = STATE_COLOURS.get(track.status, (255, 255, 255))
    c = panorama.direction_to_pixel(track.corners_rad[:, 0], track.corners_rad[:, 1])
    if np.ptp(c[:, 0]) < panorama.width / 2:  # not split by the seam
        cv2.polylines(pano, [np.round(c).astype(np.int32)], True, colour, 2)
    x0, y0, x1, y1 = (int(round(v)) for v in track.search_box_view_px)
    cv2.rectangle(view_img, (x0, y0), (x1, y1), (80, 160, 255), 1)  # search region
    cv2.polylines(view_img, [np.round(track.corners_view_px).astype(np.int32)], True, colour, 1)


def draw_waypoints(
    pano: np.ndarray, view_img: np.ndarray, panorama: Panorama, view: VirtualView, snap: Snapshot
) -> None:
    """Each waypoint below the horizon, where its ground point is seen now: a numbered
    circle on the panorama, a circle in the view."""
    if snap.nav is None:
        return
    for w in snap.nav.waypoints:
        az, el = w.azimuth_rad, w.elevation_rad
        if el >= -math.radians(1):
            continue  # above the horizon: not where the ground point is seen
        c = panorama.direction_to_pixel(az, el).reshape(2)
        cv2.circle(pano, (int(c[0]), int(c[1])), 5, WAYPOINT_COLOUR, 2)
        cv2.putText(
            pano,
            str(w.number),
            (int(c[0]) + 6, int(c[1]) - 4),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            WAYPOINT_COLOUR,
            1,
        )
        q = view.ray_to_pixel(direction_to_ray(az, el))
        if np.all(np.isfinite(q)) and view.contains(q):
            cv2.circle(view_img, (int(q[0]), int(q[1])), 5, WAYPOINT_COLOUR, 2)


def status_lines(snap: Snapshot, info: SessionInfo, frames_per_s: float) -> list[str]:
    """The status panel's lines (Markdown)."""
    track, t = snap.track, snap.telemetry
    lines = [
        f"**{snap.mode_status}** · mode {snap.mode} · tracker: {track.status if track else '—'}",
        f"speed {t.forward_m_s if t else 0:.2f} m/s (cmd {snap.command.forward_m_s:.2f},"
        f" limit {snap.speed_limit_m_s:.2f}) · yaw rate {t.yaw_rate_rad_s if t else 0:.2f}"
        f" rad/s (cmd {snap.command.yaw_rate_rad_s:.2f})",
        f"camera {frames_per_s:.1f} frames/s · loop cycle {snap.cycle_s * 1e3:.1f} ms",
    ]
    if track is not None:
        w, h = track.template_size_px
        lines.append(
            f"residual {track.residual:.2f} · correlation {track.correlation:.2f} ·"
            f" template {w:.0f}×{h:.0f} px · tracker {track.time_s * 1000:.1f} ms"
        )
    if t is not None:
        lines.append(
            f"{info.kind} · mode {t.mode or '—'} · "
            f"{'armed' if t.armed else 'disarmed'} · battery {t.battery_v:.1f} V · "
            f"link {t.link_age_s * 1000:.0f} ms, {t.link_quality:.0%}"
        )
        if t.faults:
            lines.append("**faults:** " + "; ".join(t.faults))
    c = snap.control
    age = c.heartbeat_age_s
    lines.append(
        f"control: {c.owner or '—'}"
        + (f" · heard {age * 1000:.0f} ms ago" if math.isfinite(age) else "")
    )
    return lines
