"""Each tracker mechanism on a case whose answer is known."""

import json
import math

import cv2
import numpy as np
import pytest

from drivers.sim.world import TEXTURE_DIR
from tracking.cameras import PinholeCamera
from tracking.frames import wrap_angle_rad
from tracking.kalman import DirectionFilter
from tracking.template import RECOVERING, TRACKING, WIDE_SEARCH, TemplateTracker, TrackerParams
from tracking.template.blooming import Band, find_bloomed_columns, suppress_blooming
from tracking.template.noise import noise_share
from tracking.template.warp import affine_shape, shape_step
from tracking.views import ViewLUT, VirtualView

W, H = 300, 200


def identity_lut() -> ViewLUT:
    """A view whose lookup table is the identity: the 'camera image' is the view itself."""
    view = VirtualView(0.0, 0.0, W, H, 175.0)
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    cam = PinholeCamera(175.0, 175.0, (W - 1) / 2, (H - 1) / 2, W, H)
    return ViewLUT(view, cam, u.copy(), v.copy())


def scene() -> np.ndarray:
    tex = cv2.imread(str(TEXTURE_DIR / "poster_astronaut.png"), cv2.IMREAD_GRAYSCALE)
    return cv2.resize(tex, (W, H), interpolation=cv2.INTER_AREA)


def warp_about(img, A, centre, shift):
    """img warped so that a point p moves to centre + A (p - centre) + shift."""
    M = np.hstack([A, (np.asarray(centre) + shift - A @ centre)[:, None]])
    return cv2.warpAffine(img, M, (W, H), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


def box_corners(box) -> np.ndarray:
    """(4, 2) float corners of an x, y, w, h box: top-left, top-right, bottom-right, bottom-left."""
    x, y, w, h = box
    return np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]], dtype=float)


def tracker(params=None):
    lut = identity_lut()
    t = TemplateTracker(lut.camera, params or TrackerParams(predict=False))
    return t, lut


def test_known_affine_warp_is_recovered_to_5_hundredths_of_a_pixel():
    img = scene()
    t, lut = tracker()
    box = (130.0, 80.0, 40.0, 40.0)
    t.start(img, lut, box)
    c = np.array([150.0, 100.0])
    A = np.array([[1.04, 0.03], [-0.02, 0.97]])
    shift = np.array([5.3, -3.7])
    st = t.update(warp_about(img, A, c, shift), 1.0)
    assert st.status == TRACKING
    x, y, w, h = box
    corners = np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]])
    expected = (corners - c) @ A.T + c + shift
    assert np.max(np.abs(st.corners_view_px - expected)) < 0.05


def test_residual_above_one_is_a_loss():
    img = scene()
    t, lut = tracker()
    t.start(img, lut, (130, 80, 40, 40))
    other = img.copy()
    rng = np.random.default_rng(0)
    other[60:140, 110:190] = rng.integers(0, 255, (80, 80), dtype=np.uint8)  # target replaced
    st = t.update(other, 1.0)
    assert st.status == RECOVERING and (st.residual > 1.0 or st.correlation < 0.8)


def test_growth_past_srmax_recuts_at_reference_size_same_centre():
    img = scene()
    t, lut = tracker(TrackerParams(predict=False, max_growth=0.3))
    t.start(img, lut, (135, 85, 30, 30))
    c = np.array([150.0, 100.0])
    ref = t.A.copy()
    for k, s in enumerate([1.1, 1.2, 1.36]):
        st = t.update(warp_about(img, np.eye(2) * s, c, np.zeros(2)), 1.0 + k)
        assert st.status == TRACKING
    assert t.recuts == 1 and t.size_history[-1].event == "grew"
    assert np.allclose(t.A, ref)  # back to the reference sampling
    assert np.allclose(t.b, c, atol=0.1)  # centred on the designated point
    assert st.template_size_px[0] == pytest.approx(30 * 1.36, rel=0.02)  # designated box kept
    # and back down: shrinking re-cuts too (reversible)
    for k, s in enumerate([1.2, 1.05, 0.95]):
        st = t.update(warp_about(img, np.eye(2) * s, c, np.zeros(2)), 10.0 + k)
    assert t.size_history[-1].event == "shrank" and st.status == TRACKING


def test_shape_drift_recuts():
    img = scene()
    t, lut = tracker(TrackerParams(predict=False, max_rotation_deg=8.0))
    t.start(img, lut, (130, 80, 40, 40))
    c = np.array([150.0, 100.0])
    for k, deg in enumerate([4.0, 8.0, 11.0]):
        a = math.radians(deg)
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        st = t.update(warp_about(img, R, c, np.zeros(2)), 1.0 + k)
    assert st.status == TRACKING and t.size_history[-1].event == "shape"
    rot, *_ = affine_shape(t.A @ t.D)
    assert abs(math.degrees(rot) - 11.0) < 0.5


def test_affine_shape_decomposition():
    a = 0.3
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    rot, sx, sy, k = affine_shape(R @ np.array([[1.2, 0.1 * 0.8], [0.0, 0.8]]))
    assert (rot, sx, sy, k) == pytest.approx((0.3, 1.2, 0.8, 0.1))


def test_shape_step_is_how_far_one_warp_reshapes_another():
    rng = np.random.default_rng(2)
    for _ in range(20):
        A, B = rng.normal(size=(2, 2)) + 2 * np.eye(2), rng.normal(size=(2, 2))
        expected = np.linalg.norm(np.linalg.solve(A, B) - np.eye(2))
        assert shape_step(A, B) == pytest.approx(expected, rel=1e-12)
    assert shape_step(np.diag([2.0, 3.0]), np.diag([2.0, 3.0]) * 1.1) == pytest.approx(
        0.1 * math.sqrt(2)
    )


def test_blooming_restored_along_the_right_curve():
    # an image that is smooth along circles about the centre and linear along radii
    cx = cy = 319.5
    v, u = np.mgrid[0:640, 0:640].astype(np.float64)
    r = np.hypot(u - cx, v - cy)
    clean = np.clip(40 + 0.6 * r + 15 * np.sin(np.arctan2(v - cy, u - cx) * 3), 0, 255).astype(
        np.uint8
    )
    for col in (300, 480):  # above/below the centre, and to its side
        bloomed = clean.copy()
        bloomed[:, col : col + 7] = 255
        bands = find_bloomed_columns(bloomed)
        assert bands == [Band(col, col + 7)]
        fixed = suppress_blooming(bloomed, cx, cy)
        band = (slice(20, 620), slice(col, col + 7))
        err = np.abs(fixed[band].astype(int) - clean[band].astype(int))
        assert np.median(err) <= 2 and np.percentile(err, 95) <= 6, (col, err.max())


def test_kalman_predicts_constant_velocity_motion():
    f = DirectionFilter(0.0, 0.1, 0.0)
    for k in range(1, 20):
        t = k * 0.1
        f.predict(t)
        f.update(0.2 * t, 0.1 - 0.05 * t)
    az, el = f.predict(2.1)
    assert az == pytest.approx(0.42, abs=1e-3) and el == pytest.approx(0.1 - 0.105, abs=1e-3)
    assert f.rates_rad_s == pytest.approx((0.2, -0.05), abs=1e-3)
    # the yaw rate input: turning left at 1 rad/s moves the target right by 0.1 rad per 0.1 s
    g = DirectionFilter(0.5, 0.0, 0.0)
    assert g.predict(0.1, yaw_rate_rad_s=1.0)[0] == pytest.approx(0.4, abs=1e-9)


def test_kalman_wraps_the_azimuth_seam():
    f = DirectionFilter(math.radians(178), 0.0, 0.0)
    for k in range(1, 10):
        f.predict(k * 0.1)
        a = math.radians(178 + 2 * k)
        f.update(math.atan2(math.sin(a), math.cos(a)), 0.0)
    assert math.degrees(f.rates_rad_s[0]) == pytest.approx(20.0, abs=0.5)
    assert math.degrees(f.direction[0]) == pytest.approx(-164.0, abs=0.5)


def test_tracking_is_reproducible(tmp_path):
    from drivers.sim.record import record
    from tracking.evaluate import run_tracker
    from tracking.evaluation.sequence import load_sequence

    seq = load_sequence(record("lighting", tmp_path / "s", duration_s=1.5, progress=False))
    a, b = run_tracker(seq), run_tracker(seq)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "time_ms"} for r in rows]
    assert strip(a) == strip(b)


def _scenario(tmp_path, start_yaw_deg, yaw_rate_deg_s, duration_s, target="poster-astronaut"):
    p = tmp_path / "turn.json"
    p.write_text(
        json.dumps(
            {
                "world": "street.json",
                "rate_hz": 15,
                "duration_s": duration_s,
                "target": target,
                "start": {"x_m": 6.0, "y_m": 0.0, "yaw_deg": start_yaw_deg},
                "script": [
                    {"until_s": duration_s, "forward_m_s": 0.0, "yaw_rate_deg_s": yaw_rate_deg_s}
                ],
            }
        )
    )
    return p


def test_view_transfer_carries_a_track_across_the_180_seam(tmp_path):
    from drivers.sim.record import record
    from tracking.evaluate import run_tracker, score_rows
    from tracking.evaluation.sequence import load_sequence

    # the poster starts at azimuth +150 deg and the vehicle turns right: it passes 180
    seq = load_sequence(
        record(_scenario(tmp_path, -150.0, -30.0, 3.0), tmp_path / "s", progress=False)
    )
    az = seq.truth.centre_deg[:, 0]
    assert az[0] > 140 and -150 < az[-1] < -100  # it really crossed the seam
    rows = run_tracker(seq)
    s = score_rows(seq, rows)
    assert all(r["status"] == "tracking" for r in rows)
    assert s.success_at_1_5 >= 0.95


def test_wide_search_finds_the_target_after_a_jump(tmp_path):
    """Knocked round by 100 deg, beyond the reach of the sweep while recovering (the
    look-alike scan's, +-40 deg), the target is found again by the wide search."""
    from app.session.intents import Designate
    from app.session.session import Session
    from drivers import open_vehicle
    from tests.sessions import poster_designation

    with open_vehicle("sim://skid-steer") as v:
        session = Session(v, v.camera, speed_limit_m_s=0.0)  # stays put
        session.step()
        session.inbox.put(Designate(poster_designation(v.sim, "poster-astronaut")))
        session.step()
        v.sim.state.yaw_rad += math.radians(100)  # knocked round: the target jumps 100 deg
        seen = []
        for _ in range(60):
            seen.append(session.step().track.status)
        assert RECOVERING in seen and WIDE_SEARCH in seen and seen[-1] == TRACKING
        # held from the re-lock on: a wrong one (a sweep's low peak taken at a residual of
        # 0.58, the bar at a loss right after the designation being none) is lost again
        assert all(s == TRACKING for s in seen[seen.index(TRACKING) :])
        centre = v.sim.world.surface("poster-astronaut").corners().mean(axis=0)
        az, el, _ = v.sim.direction_of(centre)
        t = session.modes["servo"].track
        assert (
            abs(math.degrees(t.azimuth_rad - az)) < 1.0
            and abs(math.degrees(t.elevation_rad - el)) < 1.0
        )


def test_the_wide_search_sweeps_a_third_of_the_sectors_a_frame():
    """Each frame of the wide search searches the sector it started in and the next third
    of the others: every sector within SWEEP_FRAMES frames."""
    from tracking.template.wide_search import SWEEP_FRAMES, WideSearch

    lut = identity_lut()
    w = WideSearch(lut.camera, lut.view, 0.0, 0.0, 1.0, (20, 20), 8, 20.0, 0.0)
    template = scene()[90:110, 140:160].astype(np.float32)
    seen = []
    for _ in range(SWEEP_FRAMES):
        sectors = [sector for _, sector, _ in w.peaks(scene(), template)]
        assert sectors[0] is w.sectors[0]
        assert len(sectors) - 1 == math.ceil((len(w.sectors) - 1) / SWEEP_FRAMES)
        seen += sectors[1:]
    assert {id(s) for s in seen} == {id(s) for s in w.sectors[1:]}


def test_a_sector_whose_peak_did_not_fit_is_searched_every_frame():
    """The sector whose peak was aligned and did not fit (a target coming out from
    behind what hid it) is searched on every frame of the sweep, besides its third, until
    the tracker lets it go; once only where its third holds it."""
    from tracking.template.wide_search import SWEEP_FRAMES, WideSearch

    lut = identity_lut()
    w = WideSearch(lut.camera, lut.view, 0.0, 0.0, 1.0, (20, 20), 8, 20.0, 0.0)
    template = scene()[90:110, 140:160].astype(np.float32)
    w.hot = w.sectors[7]
    for _ in range(2 * SWEEP_FRAMES):
        sectors = [sector for _, sector, _ in w.peaks(scene(), template)]
        assert sum(s is w.hot for s in sectors) == 1
    w.hot = None
    sectors = [sector for _, sector, _ in w.peaks(scene(), template)]
    assert len(sectors) - 1 == math.ceil((len(w.sectors) - 1) / SWEEP_FRAMES)


def test_the_wide_search_sweeps_the_sectors_nearest_its_start_first():
    """The sectors go out from the start either way (0, +20, -20, +40, ...): a sweep's
    first frame holds the +-60 deg that a turn while the target was hidden most likely
    carried it into."""
    from tracking.template.wide_search import WideSearch

    lut = identity_lut()
    w = WideSearch(lut.camera, lut.view, 0.3, 0.0, 1.0, (20, 20), 8, 20.0, 0.0)
    offsets = [math.degrees(wrap_angle_rad(s.view.azimuth_rad - 0.3)) for s in w.sectors]
    assert offsets[:7] == pytest.approx([0, 20, -20, 40, -40, 60, -60], abs=1e-6)
    assert [abs(o) for o in offsets] == pytest.approx(sorted(abs(o) for o in offsets))
    assert len(offsets) == 18 and max(offsets) == pytest.approx(180, abs=1e-6)


def _far_jump(t, img, dx, dt=1 / 15, hidden_s=0.8):
    """The target hidden (a brick wall over the scene) for hidden_s, then back dx view
    pixels away (beyond the recovery search's reach); the statuses after it shows."""
    wall = cv2.resize(cv2.imread(str(TEXTURE_DIR / "brick.png"), cv2.IMREAD_GRAYSCALE), (W, H))
    n = round(hidden_s / dt)
    hidden = [t.update(wall, (1 + i) * dt).status for i in range(n)]
    assert TRACKING not in hidden
    moved = np.roll(img, dx, axis=1)
    return [t.update(moved, (1 + n + i) * dt) for i in range(10)]


def test_a_target_carried_beyond_the_recoverys_reach_is_found_while_recovering():
    """Hidden for 0.8 s while the vehicle turned (a turn begun behind a pole, which the
    coasting guess, on the motion before, cannot know), the target shows again 80 px
    (25 deg) off: the sweep, running with the recovery once it has lasted
    RECOVERY_SWEEP_AFTER_S, finds it within two frames, long before the wide search would
    (2 s)."""
    img = scene()
    t, lut = tracker()
    t.start(img, lut, (130, 80, 40, 40))
    after = _far_jump(t, img, 80)
    first = next(i for i, st in enumerate(after) if st.status == TRACKING)
    assert first <= 1  # (the sectors beside the start's are searched over two frames)
    assert all(st.status == TRACKING for st in after[first:])
    az, el = lut.view.pixel_to_direction_fast(230.0, 100.0)  # where it shows now
    assert abs(after[first].azimuth_rad - az) < math.radians(0.3)
    assert abs(after[first].elevation_rad - el) < math.radians(0.3)


@pytest.mark.parametrize("seed", [1, 2])
def test_a_target_carried_off_and_neared_while_hidden_is_found_while_recovering(seed):
    """As above, and 1.3 times larger when it shows (the vehicle drove on toward it), in
    noise of 25 grey levels (a target of little detail: the scene blurred): the sweep's
    peak, aligned from the template's size, must grow the warp by more than one frame's
    step at a residual (0.2) that does not allow it; aligned from 1.3 times it too, it
    re-locks on the frame after it shows, where it is (before: never)."""
    img = cv2.GaussianBlur(scene(), (0, 0), 1.5)
    t, lut = tracker()
    t.start(img, lut, (80, 130, 40, 40))
    wall = cv2.resize(cv2.imread(str(TEXTURE_DIR / "brick.png"), cv2.IMREAD_GRAYSCALE), (W, H))
    for i in range(12):
        assert t.update(wall, (1 + i) / 15).status != TRACKING
    near = warp_about(img, 1.3 * np.eye(2), (99.5, 149.5), np.array([80.0, 0.0]))
    rng = np.random.default_rng(seed)
    after = [t.update(_noisy(rng, near, 25.0), (13 + i) / 15) for i in range(8)]
    assert [st.status == TRACKING for st in after] == [False] + [True] * 7
    az, el = lut.view.pixel_to_direction_fast(179.5, 149.5)
    for st in after[1:]:
        assert abs(st.azimuth_rad - az) < math.radians(0.4)
        assert abs(st.elevation_rad - el) < math.radians(0.4)


@pytest.mark.parametrize(("dx", "stretched"), [(80, False), (100, False), (100, True)])
def test_a_copy_beyond_the_local_scan_is_not_taken_while_the_target_is_hidden(dx, stretched):
    """A copy of the poster 80 or 100 px (25 or 30 deg) beside the target, beyond the
    look-alike scan's local reach (+-64 px), as it is or stretched 1.15 across and 0.87
    up (so that it scores under rho_min, 0.68, and over the sweep's 0.6): hidden for
    1.2 s, the target is not taken for the copy by the sweep while recovering (the
    scan's sectors remember it), and is held again where it is once it shows. (Second
    readings found the copy claimed from the seventh hidden frame on, and held after the
    target came back; and then the stretched one, which the scan did not remember.)"""
    img = scene().copy()
    patch = img[40:160, 90:210].copy()
    A = np.diag([1.15, 0.87]) if stretched else np.eye(2)
    c = np.array([60.0, 60.0])
    M = np.hstack([A, (c - A @ c)[:, None]])
    stretched = cv2.warpAffine(patch, M, (120, 120), borderMode=cv2.BORDER_REFLECT)
    img[70:130, 120 + dx : 180 + dx] = stretched[30:90, 30:90]  # the copy
    brick = cv2.resize(cv2.imread(str(TEXTURE_DIR / "brick.png"), cv2.IMREAD_GRAYSCALE), (W, H))
    hidden = img.copy()
    hidden[60:140, 110:190] = brick[60:140, 110:190]  # the target hidden, the copy not
    t, lut = tracker()
    t.start(img, lut, (130, 80, 40, 40))
    for k in range(1, 11):
        assert t.update(img, k / 15).status == TRACKING
    assert all(t.update(hidden, k / 15).status != TRACKING for k in range(11, 29))
    back = [t.update(img, k / 15) for k in range(29, 40)]
    assert back[-1].status == TRACKING
    az, _ = lut.view.pixel_to_direction_fast(150.0, 100.0)
    assert abs(back[-1].azimuth_rad - az) < math.radians(0.5)


def test_ecc_aligner_recovers_the_same_warp():
    img = scene()
    t, lut = tracker(TrackerParams(predict=False, aligner="ecc"))
    box = (130.0, 80.0, 40.0, 40.0)
    t.start(img, lut, box)
    c = np.array([150.0, 100.0])
    A = np.array([[1.04, 0.03], [-0.02, 0.97]])
    st = t.update(warp_about(img, A, c, np.array([5.3, -3.7])), 1.0)
    x, y, w, h = box
    corners = np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]])
    expected = (corners - c) @ A.T + c + np.array([5.3, -3.7])
    assert st.status == TRACKING and np.max(np.abs(st.corners_view_px - expected)) < 0.2


def test_kalman_bootstrap_does_not_count_the_vehicles_turn_twice():
    w = 0.5  # the vehicle turns left at 0.5 rad/s; the target itself stands still
    f = DirectionFilter(0.3, 0.0, 0.0)
    for k in range(1, 6):
        t = k * 0.1
        pred = f.predict(t, yaw_rate_rad_s=w)[0]
        assert pred == pytest.approx(0.3 - w * t, abs=1e-3)
        f.update(0.3 - w * t, 0.0)
    assert f.rates_rad_s[0] == pytest.approx(0.0, abs=1e-3)


@pytest.mark.parametrize("correct", [True, False])
def test_drift_of_the_designated_box_is_corrected_on_the_first_template(correct):
    """A box grown 1.6 times (a re-cut on the way) whose carried shape has drifted by 8 %:
    aligning the first template over the whole box brings its corners back within half
    a pixel; without the correction the drift stays."""
    img = scene()
    t, lut = tracker(TrackerParams(predict=False, correct_drift=correct))
    box = (135.0, 85.0, 30.0, 30.0)
    t.start(img, lut, box)
    c = np.array([150.0, 100.0])
    grown = warp_about(img, np.eye(2) * 1.6, c, np.zeros(2))
    for k, s in enumerate([1.15, 1.3, 1.45, 1.6]):
        st = t.update(warp_about(img, np.eye(2) * s, c, np.zeros(2)), 1.0 + k)
    assert st.status == TRACKING and t.recuts >= 1
    t.D = t.D @ np.diag([1.08, 0.95])  # the drift re-cuts can add up to
    for k in range(6):
        st = t.update(grown, 10.0 + k)
    x, y, w, h = box
    expected = (np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]]) - c) * 1.6 + c
    err = np.abs(st.corners_view_px - expected).max()
    if correct:
        assert err < 0.5 and t.drift_corrections >= 1
    else:
        assert err > 1.0 and t.drift_corrections == 0


def test_a_grown_box_seen_obliquely_is_followed_by_the_correction():
    """The target grows 1.6 times and turns away (a keystone: no affine map makes it):
    the corrected box's corners follow the homography within half a pixel; the affine
    track alone misses them by more."""
    img = scene()
    c = np.array([150.0, 100.0])
    box = (135.0, 85.0, 30.0, 30.0)
    x, y, w, h = box
    corners = np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]])

    def seen(s, k):
        """The scene scaled by s about c, with a perspective term k along x."""
        Hm = np.array([[s, 0, 0], [0, s, 0], [k, 0, 1.0]])
        T = np.array([[1, 0, c[0]], [0, 1, c[1]], [0, 0, 1.0]])
        return T @ Hm @ np.linalg.inv(T)

    errors = {}
    for correct in (True, False):
        t, lut = tracker(TrackerParams(predict=False, correct_drift=correct))
        t.start(img, lut, box)
        steps = [(1.15, 0.001), (1.3, 0.002), (1.45, 0.003), (1.6, 0.004)] + [(1.6, 0.004)] * 6
        for i, (s, k) in enumerate(steps):
            M = seen(s, k)
            st = t.update(cv2.warpPerspective(img, M, (W, H), flags=cv2.INTER_CUBIC), 1.0 + i)
            assert st.status == TRACKING
        p = np.c_[corners, np.ones(4)] @ seen(1.6, 0.004).T
        errors[correct] = np.abs(st.corners_view_px - p[:, :2] / p[:, 2:]).max()
    assert errors[True] < 0.5 < errors[False], errors


def test_a_glowing_bloom_is_measured_and_taken_away():
    # textured content, a saturated core and a soft glow that fades over ~20 columns
    rng = np.random.default_rng(0)
    clean = cv2.GaussianBlur(rng.uniform(40, 160, (480, 640)).astype(np.float32), (0, 0), 2.0)
    u = np.arange(640, dtype=np.float32)
    dist = np.maximum(0.0, np.maximum(300 - u, u - 305))
    glow = 255.0 * np.exp(-0.5 * (dist / 6.0) ** 2)
    bloomed = np.clip(clean + glow[None, :], 0, 255).astype(np.uint8)
    bands = find_bloomed_columns(bloomed)
    assert len(bands) == 1 and bands[0].glow is not None
    b = bands[0]
    assert b.u0 <= 300 and b.u1 >= 306  # the saturated core, and what the glow saturated
    fixed = suppress_blooming(bloomed, 319.5, 239.5, None, bands)
    outside = np.r_[b.u1 + 2 : b.u1 + 30, b.u0 - 30 : b.u0 - 2]
    err = np.abs(fixed[:, outside].astype(int) - clean[:, outside].astype(int))
    before = np.abs(bloomed[:, outside].astype(int) - clean[:, outside].astype(int))
    assert np.median(err) <= 2 and np.percentile(err, 95) <= 6, np.percentile(err, 95)
    assert np.percentile(before, 95) > 20  # the glow was there to take away


def test_tracking_through_a_glowing_bloom(tmp_path):
    # held out: a bloom with a soft halo over the target as the robot yaws (the paper's
    # suppression alone lost it within frames: success 0.03)
    from drivers.sim.record import record
    from tracking.evaluate import run_tracker, score_rows
    from tracking.evaluation.sequence import load_sequence

    seq = load_sequence(
        record("held_out/bloom_halo", tmp_path / "halo", duration_s=6.0, progress=False)
    )
    rows = run_tracker(seq)
    s = score_rows(seq, rows)
    assert s.success_at_1_5 >= 0.7, s.success_at_1_5
    assert s.false_lock is None and rows[-1]["status"] == "tracking"


def test_the_glow_measures_column_medians_as_nanmedian_does():
    import warnings

    from tracking.template.blooming import _column_medians

    rng = np.random.default_rng(0)
    for _ in range(100):
        h, w = (int(v) for v in rng.integers(1, 40, 2))
        values = rng.normal(size=(h, w)).astype(np.float32)
        valid = rng.random((h, w)) > 0.3
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a column with no valid row
            want = np.nan_to_num(np.nanmedian(np.where(valid, values, np.nan), axis=0))
        assert np.allclose(_column_medians(values, valid), want, atol=1e-6)


def _pole(img, x0, width, level=30):
    """img with an upright dark pole, width pixels wide from column x0."""
    out = img.copy()
    out[:, x0 : x0 + width] = level
    return out


def test_a_pole_across_part_of_the_target_is_left_out_not_a_loss():
    """A pole over a quarter of the template, off its centre: the rest is aligned on its
    own and the track holds, to a tenth of a pixel; the template is not re-cut with the
    pole in it. Over the designated centre, the same pole is a loss (what the operator
    chose is not seen)."""
    img = scene()
    t, lut = tracker()
    t.start(img, lut, (130, 80, 40, 40))
    shift = np.array([2.4, -1.3])
    moved = warp_about(img, np.eye(2), np.array([150.0, 100.0]), shift)
    recuts = t.recuts
    st = t.update(_pole(moved, 163, 8), 1.0)
    assert st.status == TRACKING
    centre = st.corners_view_px.mean(axis=0)
    assert np.max(np.abs(centre - (np.array([150.0, 100.0]) + shift))) < 0.1
    assert t.recuts == recuts
    t2, lut2 = tracker()
    t2.start(img, lut2, (130, 80, 40, 40))
    assert t2.update(_pole(moved, 147, 8), 1.0).status != TRACKING


def _rock_pole(img, x0, width):
    """img with an upright pole of rocks (gravel at half its contrast, a little brighter
    than the poster's mean), width pixels wide from column x0."""
    rocks = cv2.resize(cv2.imread(str(TEXTURE_DIR / "gravel.png"), cv2.IMREAD_GRAYSCALE), (W, H))
    rocks = np.clip((rocks.astype(np.float32) - rocks.mean()) * 0.5 + 90, 0, 255)
    out = img.copy()
    out[:, x0 : x0 + width] = rocks[:, x0 : x0 + width].astype(np.uint8)
    return out


@pytest.mark.parametrize(("pole_x0", "claimed"), [(156, True), (158, True), (150, False)])
def test_a_target_coming_out_from_behind_a_pole_is_re_locked_on_the_part_seen(
    pole_x0, claimed
):  # (box: columns 130-170)
    """Hidden behind a wall for 0.8 s, a dark target shows again with a pole of rocks
    still over its right 35 % (30 %). The whole template's error, normalised over a patch
    the rocks widen, shows only the pole's core, and the fit about it fails: at 35 %,
    before, not one of eight frames was claimed. The fit over the part seen (the band
    grown until it no longer changes, both sides normalised over the rest) re-locks
    where the target is. The same pole over the designated centre is never claimed.
    (At 40 % it is not re-locked either: noticed, left.)"""
    img = scene().astype(np.float32)
    img = np.clip(img - img.mean() + 60, 0, 255).astype(np.uint8)  # a dark poster
    t, lut = tracker()
    t.start(img, lut, (130, 80, 40, 40))
    assert all(t.update(img, k / 15).status == TRACKING for k in range(1, 6))
    wall = cv2.resize(cv2.imread(str(TEXTURE_DIR / "brick.png"), cv2.IMREAD_GRAYSCALE), (W, H))
    assert all(t.update(wall, k / 15).status != TRACKING for k in range(6, 18))
    back = _rock_pole(img, pole_x0, 30)
    after = [t.update(back, k / 15) for k in range(18, 26)]
    held = [st for st in after if st.status == TRACKING]
    assert bool(held) == claimed, [st.status for st in after]
    if claimed:  # and held from the re-lock on (a second reading found it dropped on the
        # frame after, where only the whole template was fitted, and re-locked again)
        first = next(k for k, st in enumerate(after) if st.status == TRACKING)
        assert all(st.status == TRACKING for st in after[first:]), [st.status for st in after]
    az, el = lut.view.pixel_to_direction_fast(150.0, 100.0)
    for st in held:
        assert abs(st.azimuth_rad - az) < math.radians(0.3)
        assert abs(st.elevation_rad - el) < math.radians(0.3)


def test_a_target_that_turned_while_hidden_is_found_again():
    """Hidden for a few frames while the body rolls 20 degrees: the recovery search tries
    the template turned, and the track comes back within the turn cycle."""
    img = scene()
    t, lut = tracker()
    t.start(img, lut, (130, 80, 40, 40))
    c = np.array([150.0, 100.0])
    hidden = img.copy()
    hidden[60:140, 110:190] = 128
    assert t.update(hidden, 1.0).status == RECOVERING
    a = math.radians(20.0)
    turned = warp_about(
        img, np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]), c, np.zeros(2)
    )
    statuses = [t.update(turned, 2.0 + k).status for k in range(5)]
    assert TRACKING in statuses, statuses
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    box = np.array([[130.0, 80.0], [170.0, 80.0], [170.0, 120.0], [130.0, 120.0]])
    expected = (box - c) @ R.T + c
    assert np.max(np.abs(t.designated_corners() - expected)) < 0.5


def test_fits_as_an_occluder_arrives_do_not_size_the_search_after_the_loss():
    """An approach (the target grows 2 % a frame) tracked cleanly; then a wall slides in
    over one side: those fits, poorer than the recent ones, are not clean, so the last
    clean fix, which sizes the recovery search and measures the growth, stays the last
    one before it. Hidden for five frames, the target is found again at the first frame
    it shows, at the size the approach has grown it to."""
    img = scene()
    t, lut = tracker(TrackerParams(predict=False))
    t.start(img, lut, (130, 80, 40, 40))
    c = np.array([150.0, 100.0])
    dt, k = 1 / 15, 0.02
    brick = cv2.resize(cv2.imread(str(TEXTURE_DIR / "brick.png"), cv2.IMREAD_GRAYSCALE), (W, H))

    def at(i):  # the scene at frame i of the approach
        return warp_about(img, np.eye(2) * math.exp(k * i), c, np.zeros(2))

    for i in range(1, 16):
        assert t.update(at(i), i * dt).status == TRACKING
    assert t._clean[0] == pytest.approx(15 * dt)
    held = []
    for i in range(16, 19):  # the wall arrives from the right
        seen = at(i)
        x0 = 172 - 5 * (i - 16)
        seen[:, x0:] = brick[:, x0:]
        if t.update(seen, i * dt).status == TRACKING and i > 16:
            held.append(t._clean[0])
    assert held, "the wall's fits were not taken at all"  # else nothing is shown here
    assert max(held) <= 16 * dt + 1e-9  # taken, but not clean
    hidden = brick.copy()
    for i in range(19, 24):
        assert t.update(hidden, i * dt).status != TRACKING
    st = t.update(at(24), 24 * dt)
    assert st.status == TRACKING
    size = st.corners_view_px[1, 0] - st.corners_view_px[0, 0]
    assert size == pytest.approx(40 * math.exp(24 * k), rel=0.03)


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / math.sqrt((a * a).sum() * (b * b).sum()))


def test_a_template_cut_from_a_noisy_frame_is_averaged_over_the_next_clean_fixes():
    """Noise of 30 grey levels: the template becomes the mean of the first aligned
    patches, and so closer to the noise-free target than the one frame it was cut from.
    In noise-free frames it stays the cut (averaging would only add alignment error)."""
    img = scene().astype(np.float64)
    rng = np.random.default_rng(3)

    def noisy():
        return np.clip(img + rng.normal(0.0, 30.0, img.shape), 0, 255).astype(np.uint8)

    clean, _ = tracker()
    clean.start(img.astype(np.uint8), identity_lut(), (130, 80, 40, 40))
    t, lut = tracker()
    t.start(noisy(), lut, (130, 80, 40, 40))
    cut = t.T.copy()
    for i in range(1, 12):
        assert t.update(noisy(), i / 15).status == TRACKING
    assert t._T_frames > 4
    assert _ncc(t.T, clean.T) > _ncc(cut, clean.T) + 0.03
    for i in range(1, 12):
        clean.update(img.astype(np.uint8), i / 15)
    assert clean._T_frames == 1


def _noisy(rng, im: np.ndarray, sigma: float, gain: float = 1.0) -> np.ndarray:
    """A camera's frame of im: its gain, then noise of sigma grey levels, in 8 bits."""
    return np.clip(im * gain + rng.normal(0.0, sigma, im.shape), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_a_match_under_rho_min_that_the_noise_explains_is_kept(seed):
    """Noise that rises to 55 grey levels (a gain turned up), faster than a second's clean
    fixes can follow, pulls the search's peak under rho_min while the fit stays as good
    as the noise allows: the target is still held, the rule following the window's
    measured noise. Something else under the same noise is still a loss. (Seed 6 lost
    50 of 89 frames with the rule on the last second's fixes alone.)"""
    img = scene().astype(np.float64)
    rng = np.random.default_rng(seed)
    t, lut = tracker()
    t.start(_noisy(rng, img, 10), lut, (130, 80, 40, 40))
    status = [t.update(_noisy(rng, img, min(55, 10 + 2 * i)), i / 15).status for i in range(1, 90)]
    assert sum(s != TRACKING for s in status) <= 2
    other = cv2.flip(img, -1)  # the scene turned over: no poster where the target was
    assert all(t.update(_noisy(rng, other, 55), (90 + i) / 15).status != TRACKING for i in range(8))


@pytest.mark.parametrize("seed", [3, 4])
@pytest.mark.parametrize(("sigma", "gain"), [(55.0, 1.0), (12.0, 0.2)])
def test_the_target_is_found_again_in_the_noise_it_was_lost_in(sigma, gain, seed):
    """Noise of 55 grey levels, or a gain fallen to 0.2 under noise of 12 (the same loss
    of signal to noise by the other road): the target, hidden behind a wall for ten
    frames, is not claimed while hidden and is held again within two frames of showing,
    though no peak there reaches rho_min. The noise measured before the loss stands for
    the re-lock and the frames that confirm it. Before, the re-lock waited on a peak that
    the noise kept under rho_min (a gain fallen to 0.2: every frame after the wall lost,
    on most seeds)."""
    img = scene().astype(np.float64)
    brick = cv2.imread(str(TEXTURE_DIR / "brick.png"), cv2.IMREAD_GRAYSCALE)
    hidden = img.copy()
    hidden[70:130, 120:180] = cv2.resize(brick, (W, H)).astype(np.float64)[70:130, 120:180]
    rng = np.random.default_rng(seed)
    t, lut = tracker()
    t.start(_noisy(rng, img, 10), lut, (130, 80, 40, 40))
    for i in range(1, 60):  # the noise or the gain changes over four seconds
        k = min(1.0, i / 45)
        seen = _noisy(rng, img, 10 + (sigma - 10) * k, 1 + (gain - 1) * k)
        assert t.update(seen, i / 15).status == TRACKING
    for i in range(60, 70):
        assert t.update(_noisy(rng, hidden, sigma, gain), i / 15).status != TRACKING
    back = [t.update(_noisy(rng, img, sigma, gain), i / 15).status for i in range(70, 100)]
    assert TRACKING in back[:2]  # (a recovery frame searches turned, or sized as it was)
    assert sum(s != TRACKING for s in back) <= 2


@pytest.mark.parametrize("wall_x", [130, 148])
def test_a_target_behind_a_flat_wall_in_heavy_noise_is_not_claimed(wall_x):
    """Noise at 55 grey levels, then a flat grey wall over the whole target (from x =
    130) or over its centre (from 148): the rest of the poster beside it matches under
    rho_min, and a flat wall in the search's window would look like noise to a measure
    over the window; none of 20 frames is claimed (seeds 0-3). (A second reading found
    15 of 20 claimed with the noise measured over the search's window, and the rule's
    margin while tracking let the poster's other half through while recovering.)"""
    img = scene().astype(np.float64)
    wall = img.copy()
    wall[:, wall_x:] = 128.0
    for seed in range(4):
        rng = np.random.default_rng(seed)
        t, lut = tracker()
        t.start(_noisy(rng, img, 10), lut, (130, 80, 40, 40))
        for i in range(1, 60):
            t.update(_noisy(rng, img, min(55, 10 + 2 * i)), i / 15)
        claimed = [t.update(_noisy(rng, wall, 55), (60 + i) / 15).status for i in range(20)]
        assert TRACKING not in claimed, seed


def test_the_noise_rule_only_lowers_rho_min_where_the_clean_fixes_are_noisy():
    """With the last second's clean fixes at r, a match under rho_min is kept only within
    the clean bar and within 0.15 of 1 - r / 2 (0.08 while recovering: the search reaches
    further), never in a clean scene (r = 0.04: the bound is over rho_min), and only on
    noise measured on five fixes or more: with fewer, on what was last so measured, for
    3 s, or not at all."""
    t, lut = tracker()
    t.start(scene(), lut, (130, 80, 40, 40))

    def keeps(r, rho, residual, fixes=8, now=1.5):
        t._residuals = [(1.0 + 0.05 * i, r, math.nan) for i in range(fixes)]
        t._now = now
        return t._noisy_match(rho, residual, t._clean_bar(1.0 + 0.05 * fixes))

    assert not keeps(0.3, 0.72, 0.4, fixes=4)  # too few fixes, and none measured before
    assert keeps(0.3, 0.72, 0.4)  # bound 0.70, bar 0.65
    assert not keeps(0.3, 0.68, 0.4)  # under the bound
    assert not keeps(0.3, 0.75, 0.7)  # over the bar
    assert keeps(0.3, 0.72, 0.4, fixes=4)  # too few: the noise measured before stands
    assert not keeps(0.3, 0.72, 0.4, fixes=4, now=4.5)  # ... for 3 s
    assert not keeps(0.04, 0.79, 0.1)  # a clean scene: bound 0.83
    keeps(0.3, 0.9, 0.1)  # (the noise measured again)
    t.status = RECOVERING  # (no fixes, no bar: the noise measured before, bound 0.77)
    assert not t._noisy_match(0.72, 0.4, math.inf)
    assert t._noisy_match(0.78, 0.4, math.inf)


def test_the_noise_rule_follows_the_boxs_noise_share():
    """Fixes at r = 0.3 in a box whose noise share (noise.py) was 0.2: in a box twice as
    noisy, r counts as 0.6 (bound 0.55, bar 1.25); ten times as noisy, 1.2, under a
    bound that stops at 0.5; in a box under half as noisy, which the noise does not
    explain, nothing under rho_min is kept. Fixes at r = 0.1 in a box ten times as noisy
    count 4 times at most: r 0.4, bound 0.65 (not 1.0 and 0.5)."""
    t, lut = tracker()
    t.start(scene(), lut, (130, 80, 40, 40))

    def keeps(rho, residual, share, r=0.3):
        t._residuals = [(1.0 + 0.05 * i, r, 0.2) for i in range(8)]
        bar = t._clean_bar(1.4)
        t._frame_noise = share  # this frame's box, as measured
        return t._noisy_match(rho, residual, bar)

    assert keeps(0.72, 0.4, 0.2)  # as noisy as the fixes: as before
    assert not keeps(0.6, 0.9, 0.2)
    assert keeps(0.6, 0.9, 0.4)  # twice as noisy
    assert not keeps(0.5, 0.9, 0.4)  # under its bound
    assert keeps(0.52, 0.9, 2.0)  # ten times: bound at its floor
    assert not keeps(0.48, 0.9, 2.0)  # under the floor
    assert keeps(0.66, 0.8, 2.0, r=0.1)  # ten times, counted 4 times
    assert not keeps(0.6, 0.8, 2.0, r=0.1)
    assert not keeps(0.72, 0.4, 0.09)  # far quieter: not the noise


def test_noise_share_measures_the_pixel_noise_under_the_image():
    """Noise of 5 to 40 grey levels on a smooth ramp is measured to 5 %, and its share is
    the noise over the whole variance; a photograph's own fine detail counts for a little
    (under 5 % of its variance); a flat image is all noise; too small an image is refused."""
    rng = np.random.default_rng(0)
    ramp = np.tile(np.linspace(40.0, 200.0, 160), (120, 1))
    for sigma in (5.0, 20.0, 40.0):
        img = ramp + rng.normal(0.0, sigma, ramp.shape)
        share = noise_share(img.astype(np.float32))
        assert share * img.var() == pytest.approx(sigma**2, rel=0.1)  # (variance: 2 x 5 %)
    assert noise_share(scene()) < 0.05
    assert noise_share(np.full((20, 20), 90, np.uint8)) == 1.0
    with pytest.raises(ValueError):
        noise_share(np.zeros((2, 40), np.float32))


def test_a_warp_carried_toward_the_views_edge_keeps_its_size_in_angles():
    """A view magnifies toward its edges (1 / cos^2 across, 1 / cos up, at the horizon):
    a warp moved there, as a coasting guess moves it, grows by as much."""
    img = scene()
    t, lut = tracker()
    t.start(img, lut, (130, 80, 40, 40))
    A = t.A.copy()
    dx = 120.0
    t._move_to((t.b[0] + dx, t.b[1]))
    theta = math.atan2(dx, 175.0)
    assert t.A[0, 0] / A[0, 0] == pytest.approx(1 / math.cos(theta) ** 2, rel=0.01)
    assert t.A[1, 1] / A[1, 1] == pytest.approx(1 / math.cos(theta), rel=0.01)
    assert abs(t.A[0, 1]) < 0.01 * A[0, 0] and abs(t.A[1, 0]) < 0.01 * A[0, 0]


def test_a_target_whose_centre_a_pole_hides_is_followed_but_not_claimed():
    """A pole over the designated centre while the target moves on 2 px a frame: never
    claimed (what the operator chose is not seen), but the warp follows the target, so
    that it is taken again where it is the frame the pole has gone."""
    img = scene()
    t, lut = tracker()
    t.start(img, lut, (130, 80, 40, 40))
    c = np.array([150.0, 100.0])
    for i in range(1, 9):
        shift = np.array([2.0 * i, 0.0])
        moved = warp_about(img, np.eye(2), c, shift)
        st = t.update(_pole(moved, int(c[0] + shift[0]) - 6, 12), i / 15)
        assert st.status != TRACKING
    assert np.max(np.abs(t.b - (c + shift))) < 1.0  # followed behind the pole
    st = t.update(warp_about(img, np.eye(2), c, shift), 9 / 15)
    assert st.status == TRACKING
    assert np.max(np.abs(st.corners_view_px.mean(axis=0) - (c + shift))) < 0.3


def test_a_walker_leaving_the_centre_is_not_claimed_before_the_centre_is_seen(tmp_path):
    """A walker crosses the poster while the vehicle turns: the fit about its band finds
    the band over the designated centre at its first aligned warp and not at its last (it
    shows less of itself once the fit has moved toward the rest). That frame is not
    claimed: no false lock while the centre is hidden, and the re-lock follows in the
    first frame it is seen."""
    from drivers.sim.record import record
    from tracking.evaluate import run_tracker, score_rows
    from tracking.evaluation.sequence import load_sequence

    seq = load_sequence(record("occlusion_turn", tmp_path / "s", duration_s=3.5, progress=False))
    assert not seq.truth.visible.all()  # the walker hid the centre
    s = score_rows(seq, run_tracker(seq))
    assert s.false_lock == 0.0
    assert all(r is not None and r <= 0.1 for r in s.recovery_s)


def _started_still():
    """The creeping-occluder tests' start: the scene, a tracker started on a 40 px box,
    the box, its template and the corners the box should keep (the target stays put)."""
    img = scene()
    t, lut = tracker()
    box = (130, 80, 40, 40)
    t.start(img, lut, box)
    return img, t, box, t.T.copy(), box_corners(box)


def test_a_pole_creeping_over_one_side_does_not_pull_the_box():
    """A pole slides in over the template's left side, 2 px a frame, while the target
    stays put. Its first columns raise the residual only a little, and the plain fit
    passes: it is checked for a band once it is not clean, and the rest is aligned on its
    own, so the box stays within a third of a pixel of the target until the pole reaches
    its centre (after a frame that passed for clean, within a pixel); nor does the pole
    get into the template."""
    img, t, box, T, expected = _started_still()
    around = t._around_occluder
    fits = []  # the fits about a band that were made

    def counted(*args):
        fits.append(around(*args))
        return fits[-1]

    t._around_occluder = counted
    for i in range(1, 10):
        st = t.update(_pole(img, 116, 12 + 2 * i), i / 15)  # its right edge reaches x = 146
        assert st.status == TRACKING
        assert np.abs(st.corners_view_px - expected).max() < (0.33 if i > 2 else 1.0), i
    assert sum(f is not None for f in fits) >= 5  # the band was found and fitted about
    assert np.array_equal(t.T, T)


def test_a_loss_a_frame_after_a_re_lock_coasts_on_the_motion_before():
    """A target moving 3 px a frame is lost (hidden), found again for one frame and lost
    again: the re-lock's fresh filter has measured no rate yet, so the coasting guess
    keeps the motion seen at the first loss (it had held still, and a vehicle in a
    turn lost the target for good; its clock starts at the second loss)."""
    img = scene()
    t, lut = tracker(TrackerParams())
    t.start(img, lut, (130, 80, 40, 40), 0.0)
    c, dt = np.array([150.0, 100.0]), 1 / 15

    def at(x):
        return warp_about(img, np.eye(2), c, np.array([x, 0.0]))

    hidden = np.full_like(img, 128)
    for k in range(1, 8):
        assert t.update(at(3.0 * k), k * dt).status == TRACKING
    assert t.update(hidden, 8 * dt).status != TRACKING
    moving = t._coast[:2]
    assert abs(moving[0]) > 0.2  # rad/s: 3 px a frame at f = 175 and 15 Hz is 0.26
    assert t.update(at(27.0), 9 * dt).status == TRACKING
    assert t.kf.rates_rad_s == (0.0, 0.0)
    assert t.update(hidden, 10 * dt).status != TRACKING
    assert t._coast == (*moving, 10 * dt)
    # two fixes after the re-lock, the filter has measured the motion itself: that is kept
    assert t.update(at(33.0), 11 * dt).status == TRACKING
    assert t.update(at(36.0), 12 * dt).status == TRACKING
    measured = t.kf.rates_rad_s
    assert t.update(hidden, 13 * dt).status != TRACKING
    assert t._coast == (*measured, 13 * dt) and measured != moving


def test_an_occluders_band_is_found_in_columns_then_in_rows_over_the_seen_samples():
    """occluder_mask on error images whose answer is known: a band of columns; a band of
    rows when no column stands out; and, with part of the box out of the view, the
    columns beyond it neither in the band nor in its share, which is of the columns the
    view holds."""
    from tracking.template.occluder import occluder_mask

    rng = np.random.default_rng(3)
    e = rng.normal(0.0, 0.2, (20, 30))
    upright = e.copy()
    upright[:, 10:14] = 2.0
    covered, share = occluder_mask(upright)
    assert covered.all(axis=0)[10:14].all() and not covered[:, :8].any()
    assert share == pytest.approx(4 / 30)
    lying = e.copy()
    lying[15:, :] = 2.0
    covered, share = occluder_mask(lying)
    assert covered.all(axis=1)[15:].all() and not covered[:13].any()
    assert share == pytest.approx(5 / 20)
    seen = np.ones(e.shape, bool)
    seen[:, :12] = False  # out of the view: its errors are no evidence
    beyond = e.copy()
    beyond[:, :12] = 5.0
    beyond[:, 16:24] = 2.0  # 8 of the 18 columns in the view
    covered, share = occluder_mask(beyond, seen)
    assert not covered[:, :12].any() and covered.all(axis=0)[16:24].all()
    assert share == pytest.approx(8 / 18)


def test_an_occluders_band_reaches_a_point_to_the_middle_of_its_edge_samples():
    """The band's core is columns 10-13 (covering 9.5-13.5 in sample coordinates) and its
    half-covered edges 9 and 14: a point is behind it up to the middle of an edge sample
    (where the occluder's edge is expected), not up to the far side of the edge sample
    (the nearest-sample test's reach: 1.5 samples beyond the core). Rows alike for a
    lying band."""
    from tracking.template.occluder import find_occluder

    rng = np.random.default_rng(5)
    e = rng.normal(0.0, 0.2, (20, 30))
    upright = e.copy()
    upright[:, 10:14] = 2.0
    band = find_occluder(upright)
    assert band.upright and list(band.core) == [10, 11, 12, 13]
    assert band.covered[:, 9].all() and band.covered[:, 14].all()
    for column, behind in ((9.0, True), (8.9, False), (8.6, False), (14.0, True), (14.1, False)):
        assert band.reaches(column, 3.0) == behind, column
    lying = e.copy()
    lying[15:, :] = 2.0
    band = find_occluder(lying)
    assert not band.upright and list(band.core) == [15, 16, 17, 18, 19]
    assert band.reaches(0.0, 14.0) and not band.reaches(29.0, 13.9)


def _walker(img, x0, x1):
    """img with a textured walker (gravel, as the scenarios' walkers) over columns x0..x1."""
    gravel = cv2.imread(str(TEXTURE_DIR / "gravel.png"), cv2.IMREAD_GRAYSCALE)
    out = img.copy()
    out[:, x0:x1] = cv2.resize(gravel, (W, H))[:, x0:x1]
    return out


def test_the_first_template_sees_a_walker_across_the_patch_but_not_a_blur():
    """The first template's error at the tracked warp has a band where a walker stands
    across the box (its left 12 of 40 px: 0.3 of the columns), and none where the whole
    patch is smeared by a turn's blur (an error spread over all the detail): the check
    that keeps a walker out of the template leaves a blurred turn's updates alone."""
    img = scene()
    t, lut = tracker()
    t.start(img, lut, (130, 80, 40, 40))
    aff = np.eye(3)
    aff[:2, :2], aff[:2, 2] = t.A @ t.D, t.b
    origin = np.zeros(2)

    def share(im):
        return t._first.occluded_share(im.astype(np.float32), origin, aff, t.P, t.n)

    assert share(img) == 0.0
    assert share(_walker(img, 100, 142)) >= 0.25
    blurred = cv2.filter2D(img, -1, np.full((1, 7), 1 / 7))  # 7 px of smear across
    assert share(blurred) == 0.0


def test_the_first_template_is_looked_at_over_the_whole_grown_box():
    """After re-cuts the template is the reference size and the designated box three
    times it: the first template is sampled over the whole box, from the view (a second
    reading found it read from the tracking window, whose replicated edges stood out as
    a band of 0.15-0.29 on a clean target, and refused its updates); a walker over the
    grown box's left third is still seen."""
    t, lut = tracker()
    t.start(scene(), lut, (130, 80, 40, 40))
    t.D = 3.0 * t.D  # (A at the reference size, as after a re-cut)
    near = warp_about(scene(), 3.0 * np.eye(2), (149.5, 99.5), np.zeros(2))
    assert not t._first_sees_occluder(near, 0.15)
    assert t._first_sees_occluder(_walker(near, 60, 130), 0.15)  # the box is 90..210


def test_a_patch_with_a_walker_the_first_template_sees_goes_into_the_template_in_no_way():
    """A walker taken into the template (as averaging in a blurred weave takes one in, a
    little at a time) fits it, and no band shows in the template's own error. In noisy
    frames, where patches are averaged in, a fix at residual 0.15 is not averaged in,
    since the first template sees the walker; a clean fix (0.05), and one on the
    walkerless patch, are. A re-cut due on the walkerless patch is made, and one on a
    patch with the walker is REFUSED."""
    t, lut = tracker()
    t.start(scene(), lut, (130, 80, 40, 40))
    t.A = t.A * 1.5  # grown past SRmax (the target nearer): a re-cut is due
    img = warp_about(scene(), 1.5 * np.eye(2), (149.5, 99.5), np.zeros(2))
    origin = np.zeros(2)
    walked = _walker(img, 100, 138).astype(np.float32)  # the box is 120..180 now
    clear = img.astype(np.float32)
    cuts = t.recuts
    assert t._maybe_recut(clear, clear, origin, 0.2, clear, 0.15) == "cut"
    assert t.recuts == cuts + 1
    t._cut_template(walked, origin)  # the walker in the template
    assert t._occluder(walked, origin)[0] is None
    t._residuals = [(k / 15, 0.15, 0.0) for k in range(8)]  # noisy fixes: patches averaged
    frames = t._T_frames
    t._average_template(walked, origin, walked, 0.15)
    assert t._T_frames == frames
    t._average_template(walked, origin, walked, 0.05)
    t._average_template(clear, origin, clear, 0.15)
    assert t._T_frames == frames + 2
    t.cut_size = tuple(v / 1.5 for v in t.cut_size)  # as though grown since: a re-cut due
    assert t._maybe_recut(walked, walked, origin, 0.2, walked, 0.15) == "refused"


def test_a_crate_rising_over_the_lower_part_does_not_pull_the_box():
    """As the creeping pole, lying: a textured crate rises over the template's lower
    rows, 2 px a frame (the vehicle nearing a low obstacle before the target). The rows
    it covers are left out, the box stays within 0.75 px of the target while the crate
    covers up to a third of it (it was pulled 2.8 px and lost), and the crate does not
    get into the template. Its band's edge over the designated centre's row hides the
    centre."""
    img, t, box, T, expected = _started_still()
    rng = np.random.default_rng(0)
    grain = cv2.GaussianBlur(rng.uniform(0, 255, img.shape).astype(np.float32), (0, 0), 1.5)
    grain = np.clip((grain - grain.mean()) * 4 + 128, 0, 255).astype(np.uint8)

    def crate(top):
        out = img.copy()
        out[top:] = grain[top:]
        return out

    for i in range(1, 10):
        st = t.update(crate(124 - 2 * i), i / 15)  # its top reaches y = 106
        assert st.status == TRACKING
        assert np.abs(st.corners_view_px - expected).max() < 0.75, i
    assert np.array_equal(t.T, T)
    # the band's rows, and whether its edge reaches the centre's row (y = 100, row 20)
    t2, lut2 = tracker()
    t2.start(img, lut2, box)
    nx, ny = t2.n
    for top, hidden in ((112, False), (102, False), (101, True)):
        covered, over_centre, share = t2._occluder(*t2._roi(crate(top), pad=2))
        rows = covered.reshape(ny, nx).all(axis=1)
        # within the crate (and its edges: a blurred row, the band's own), to the last rows
        assert rows[-5:].all() and not rows[: top - box[1] - 2].any(), top
        assert over_centre == hidden and share <= 0.5, top


def test_a_followed_target_keeps_its_shape_behind_the_pole():
    """While the pole hides the designated centre, the fit about it is pulled out of
    shape: the track follows where the target is, but the warp keeps its own size."""
    img = scene()
    t, lut = tracker()
    t.start(img, lut, (130, 80, 40, 40))
    A = t.A.copy()
    c = np.array([150.0, 100.0])
    for i in range(1, 6):
        shift = np.array([2.0 * i, 0.0])
        seen = _pole(warp_about(img, np.eye(2), c, shift), int(c[0] + shift[0]) - 8, 16)
        assert t.update(seen, i / 15).status == RECOVERING
    assert np.max(np.abs(t.b - (c + shift))) < 1.0  # followed
    assert np.abs(t.A - A).max() < 0.01 * A[0, 0]  # the fits about it moved it by 2 %


def _grown_and_drifted():
    """The drift correction test's start: a box grown 1.6 times about c (a re-cut on the
    way) whose carried shape is then made to drift by 8 %: the scene, the tracker, c, and
    the corners the box should have."""
    img = scene()
    t, lut = tracker(TrackerParams(predict=False))
    box = (135.0, 85.0, 30.0, 30.0)
    t.start(img, lut, box)
    c = np.array([150.0, 100.0])
    for k, s in enumerate([1.15, 1.3, 1.45, 1.6]):
        st = t.update(warp_about(img, np.eye(2) * s, c, np.zeros(2)), 1.0 + k)
    assert st.status == TRACKING and t.recuts >= 1
    t.D = t.D @ np.diag([1.08, 0.95])
    return img, t, c, (box_corners(box) - c) * 1.6 + c


def test_the_drift_correction_leaves_out_a_pole_across_the_box():
    """As the drift correction test, with a pole across a sixth of the grown box: the
    first template is aligned on the rest, and the corners come back within half a pixel
    (a band across the box used to refuse the correction, and the drift stayed)."""
    img, t, c, expected = _grown_and_drifted()
    assert np.abs(t.designated_corners() - expected).max() > 1.0
    poled = _pole(warp_about(img, np.eye(2) * 1.6, c, np.zeros(2)), 158, 8)
    before = t.drift_corrections
    for _ in range(3):
        t._correct_drift(poled)
    assert t.drift_corrections > before
    assert np.abs(t.designated_corners() - expected).max() < 0.5


def test_the_drift_correction_holds_a_box_reaching_out_of_the_view():
    """As the drift correction test, with the grown target moved up until an eighth of
    its box is beyond the view's top edge (a target that fills the view, close by): the
    first template is aligned on the part the view holds, and every corner, those out of
    the view too, comes back within half a pixel (such a box used to refuse the
    correction, and the drift stayed)."""
    img, t, c, expected = _grown_and_drifted()
    up = np.array([0.0, -82.0])  # the grown box's top (24 px above its centre) at -6
    t.b = t.b + up
    expected = expected + up
    assert expected[:, 1].min() < 0 and np.abs(t.designated_corners() - expected).max() > 1.0
    moved = warp_about(img, np.eye(2) * 1.6, c, up)
    before = t.drift_corrections
    for _ in range(3):
        t._correct_drift(moved)
    assert t.drift_corrections > before
    assert np.abs(t.designated_corners() - expected).max() < 0.5


def test_a_template_far_off_its_views_axis_moves_to_a_nearer_view(tmp_path):
    """A point turn carries a large poster across the views: each time its template
    reaches MAX_OFF_AXIS_DEG off its view's axis it moves to a nearer bank view, long
    before the view's edge (40 deg), where a pinhole view bends it most."""
    from drivers.sim.record import record
    from tracking.evaluate import run_tracker, score_rows
    from tracking.evaluation.sequence import load_sequence
    from tracking.template.tracker import MAX_OFF_AXIS_DEG

    seq = load_sequence(
        record(_scenario(tmp_path, 20.0, -25.0, 2.5), tmp_path / "s", progress=False)
    )
    rows = run_tracker(seq)
    assert score_rows(seq, rows).success_at_1_5 >= 0.95
    tr = TemplateTracker(seq.camera, TrackerParams(), None)
    st = tr.start(seq.image(0), ViewLUT.build(seq.camera, seq.init.view), seq.init.box, 0.0)
    from tracking.views import ViewBank

    tr.bank = ViewBank(seq.camera, width=seq.init.view.width, height=seq.init.view.height)
    worst = 0.0
    for i in range(1, len(seq.frame_paths)):
        st = tr.update(seq.image(i), float(seq.truth.time_s[i]))
        v = st.view
        r = np.hypot(*(st.corners_view_px - [(v.width - 1) / 2, (v.height - 1) / 2]).T)
        worst = max(worst, math.degrees(math.atan2(float(r.max()), v.f)))
    assert tr.transfers >= 2
    assert worst < MAX_OFF_AXIS_DEG + 3.0  # a frame's turn (1.7 deg) past the bar at most


@pytest.mark.parametrize("x_px", [245.0, 170.0])
def test_a_template_cut_far_off_axis_is_cut_again_in_the_view_it_moves_to(x_px):
    """A template cut 36 deg off its view's axis (magnified unevenly across, which no
    affine warp undoes elsewhere) moves to a view about the target and is cut again
    there, at the first clean fix ("view"); one cut 17 deg off the axis is kept when the
    track moves."""
    from tracking.frames import ray_to_direction
    from tracking.template.tracker import RECUT_OFF_AXIS_DEG

    img = scene()
    t, lut = tracker(TrackerParams(predict=False))
    t.start(img, lut, (x_px, 85.0, 30.0, 30.0))
    far = t._cut_off_axis > math.radians(RECUT_OFF_AXIS_DEG)
    assert far == (x_px > 200)
    if not far:  # (near the axis nothing moves it: move it by hand)
        az, el = ray_to_direction(t.lut.view.pixel_to_ray(t.b))
        t.transfer_to(ViewLUT.build(t.camera, VirtualView(float(az), float(el), W, H, 175.0)))
    for k in range(3):
        st = t.update(img, 1.0 + k)
        assert st.status == TRACKING
    assert t.transfers == 1
    events = [e.event for e in t.size_history]
    if far:
        assert events == ["start", "view"] and t._cut_off_axis < math.radians(10.0)
    else:
        assert events == ["start"]


def test_a_box_squashed_far_from_the_first_ones_shape_is_a_loss():
    """The target squashed across, 10 % a frame: the box follows it for a while, is not
    re-cut once its aspect is 1.5 times the first box's, and past 2.5 times it is a loss
    (a box collapsing onto a pole's edge, not a view of the target)."""
    from tracking.template.tracker import MAX_ASPECT

    img = scene()
    t, lut = tracker()
    t.start(img, lut, (130, 80, 40, 40))
    c = np.array([150.0, 100.0])
    statuses, aspects = [], []
    for i in range(1, 16):
        recuts = t.recuts
        st = t.update(warp_about(img, np.diag([0.9**i, 1.0]), c, np.zeros(2)), i / 15)
        statuses.append(st.status)
        if st.status == TRACKING:
            w, h = box_wh(st.corners_view_px)
            aspects.append(h / w)
            if h / w > 1.55:
                assert t.recuts == recuts, i  # not cut again so far from the first shape
    assert statuses[0] == TRACKING and statuses[-1] != TRACKING
    assert 1.5 < max(aspects) < MAX_ASPECT * 1.05


def box_wh(corners: np.ndarray) -> tuple[float, float]:
    return float(corners[1, 0] - corners[0, 0]), float(corners[3, 1] - corners[0, 1])


def test_a_search_about_a_tiny_warp_stays_bounded():
    """A warp shrunk far below a view pixel a sample would make the search's window in
    samples, and its time, grow without bound: the reach is capped."""
    from tracking.template.tracker import MAX_SEARCH_SAMPLES

    t, lut = tracker()
    t.start(scene(), lut, (130, 80, 40, 40))
    assert t._search_samples(0.01, 64) == MAX_SEARCH_SAMPLES
    assert t._search_samples(1.0, 32) == 32
