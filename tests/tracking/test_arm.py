"""The arm monitor's tracking: the model as data, hidden lines, line segments, the
Mahalanobis gate, the LM fit, the joint filter, the tracker on rendered frames, the
calibration, and the envelope monitor's faults and recovery position."""

import json
import math

import numpy as np
import pytest

from app.monitor.envelope import Envelope, EnvelopeMonitor
from drivers.sim.arm import (
    BOARD_INNER,
    ArmScene,
    SimulatedArm,
    board_points_base,
    default_camera,
    random_trajectory,
    render_arm,
)
from tracking.arm.fit import fit_joints
from tracking.arm.lines import LineExtractor, midpoint_form
from tracking.arm.model import (
    ARM_DIR,
    camera_from_chessboard,
    edge_points_m,
    end_effector_m,
    load_arm_model,
    look_at_camera,
    project_model_points,
    visible_lines,
)
from tracking.arm.tracker import (
    GATE_SQ,
    ArmEstimate,
    ArmTracker,
    initialise,
    mahalanobis_sq,
    match_lines,
)
from tracking.errors import ArmModelError, CalibrationError
from tracking.kalman import JointFilter

MODEL = load_arm_model()
CAMERA = default_camera()


def inside_poses(rng, n):
    env = Envelope.from_model(MODEL)
    lo, hi = env.joint_limits_rad[:, 0] + 0.15, env.joint_limits_rad[:, 1] - 0.15
    return [rng.uniform(lo, hi) for _ in range(n)]


# ------------------------------------------------------------------------- the model
def test_the_model_is_data_and_bad_files_are_refused(tmp_path):
    assert MODEL.dof == 3 and len(MODEL.solids) == 4
    doc = json.loads((ARM_DIR / "three_joint.json").read_text())
    bad = dict(doc, joints=[dict(doc["joints"][0], parent="forearm")] + doc["joints"][1:])
    (tmp_path / "chain.json").write_text(json.dumps(bad))
    with pytest.raises(ArmModelError, match="parent"):
        load_arm_model(tmp_path / "chain.json")
    tetra = {
        "name": "base",
        "vertices_m": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "faces": [[0, 1, 2], [0, 1, 3], [0, 3, 2], [1, 2, 3]],  # the first loop turned inward
    }
    concave = dict(doc, links=[tetra] + doc["links"][1:])
    (tmp_path / "winding.json").write_text(json.dumps(concave))
    with pytest.raises(ArmModelError, match="counter-clockwise"):
        load_arm_model(tmp_path / "winding.json")
    (tmp_path / "junk.json").write_text("not json")
    with pytest.raises(ArmModelError):
        load_arm_model(tmp_path / "junk.json")
    with pytest.raises(ArmModelError):
        load_arm_model("no_such_arm")


def test_hidden_lines_are_removed():
    rng = np.random.default_rng(0)
    for q in inside_poses(rng, 20):
        lines = visible_lines(MODEL, CAMERA, q)
        for k in (1, 2, 3):
            assert (lines.link == k).sum() <= 9  # a convex box never shows more than 9 edges
        assert len(lines) >= 6
    # the forearm folded straight back over the upper arm, seen from above-behind the
    # arm, hides part of the upper arm: fewer of its lines than with the forearm straight
    straight = visible_lines(MODEL, CAMERA, [0.0, math.radians(30), math.radians(-10)])
    folded = visible_lines(MODEL, CAMERA, [0.0, math.radians(30), math.radians(-145)])
    s_len = np.linalg.norm(np.diff(straight.endpoints_px[straight.link == 2], axis=1), axis=2).sum()
    f_len = np.linalg.norm(np.diff(folded.endpoints_px[folded.link == 2], axis=1), axis=2).sum()
    assert f_len < s_len


# ------------------------------------------------------------------ line segments
def test_thick_line_double_edges_merge_and_orientation_is_modulo_pi():
    img = np.full((120, 200), 40, np.uint8)
    img[58:61, 20:180] = 220  # a 3 px thick bar: LSD sees both of its edges
    segs = LineExtractor().extract(img)
    long = segs.midpoint_form[segs.midpoint_form[:, 3] > 100]
    assert len(long) == 1  # the two opposite edges became one line
    assert abs(long[0, 1] - 59.0) < 1.0
    assert long[0, 2] < 0.05 or long[0, 2] > math.pi - 0.05
    mf = midpoint_form(np.array([[[0, 0], [10, 10]], [[10, 10], [0, 0]]]))
    assert np.allclose(mf[0, 2], mf[1, 2]) and 0 <= mf[0, 2] < math.pi


# ---------------------------------------------------------------- the Mahalanobis gate
def test_mahalanobis_gate_accepts_and_rejects_the_right_pairs():
    model = np.array([[100.0, 100.0, 0.0, 80.0]])  # a horizontal 80 px line
    var = np.array([[2.0**2, 2.0**2, math.radians(2) ** 2]])
    data = np.array(
        [
            [100.0, 101.0, 0.0, 80.0],  # 1 px across: accept
            [120.0, 100.5, math.pi - 0.01, 40.0],  # a fragment, direction modulo pi: accept
            [100.0, 110.0, 0.0, 80.0],  # 10 px across: reject
            [100.0, 100.0, math.radians(20), 80.0],  # turned 20 degrees: reject
            [100.0, 100.0, 0.0, 160.0],  # twice as long: reject
        ]
    )
    d2 = mahalanobis_sq(model, var, data)[0]
    assert d2[0] < GATE_SQ and d2[1] < GATE_SQ
    assert d2[2] > GATE_SQ and d2[3] > GATE_SQ and d2[4] > GATE_SQ
    assert d2[0] == pytest.approx(0.25 + (0.0 / (0.1 * 80 + 2)) ** 2)  # 1 px / 2 px, squared
    # the nearest under the gate wins; one data line serves one model line
    two = np.array([[3.0, 1.0], [0.5, 20.0]])
    assert match_lines(two).tolist() == [1, 0]
    assert match_lines(np.array([[11.0, 12.0]])).tolist() == [-1]


# -------------------------------------------------------------------------- the fit
def test_lm_converges_from_a_perturbed_start():
    rng = np.random.default_rng(3)
    for q in inside_poses(rng, 5):
        lines = visible_lines(MODEL, CAMERA, q)
        pts = edge_points_m(MODEL, lines).reshape(-1, 3)
        link = np.repeat(lines.link, 2)
        p = project_model_points(MODEL, CAMERA, q, link, pts).reshape(-1, 2, 2)
        d = p[:, 1] - p[:, 0]
        n = np.column_stack([-d[:, 1], d[:, 0]]) / np.linalg.norm(d, axis=1)[:, None]
        data = np.repeat(np.column_stack([n, (n * p[:, 0]).sum(axis=1)]), 2, axis=0)
        start = q + np.radians(rng.uniform(-6, 6, 3))
        fit, r = fit_joints(MODEL, CAMERA, start, link, pts, data)
        assert np.abs(fit - q).max() < 1e-5
        assert np.abs(r).max() < 1e-3


# ------------------------------------------------------------------------ the filter
def test_filter_predicts_a_constant_velocity_motion():
    q0, w = np.array([0.1, 0.5, -1.0]), np.array([0.3, -0.2, 0.5])
    f = JointFilter(q0, 0.0)
    for i in range(1, 12):
        t = i / 30
        f.predict(t)
        f.update(q0 + w * t)
    pred = f.predict(12 / 30)
    assert np.abs(pred - (q0 + w * 12 / 30)).max() < 1e-3
    assert np.abs(f.rates_rad_s - w).max() < 1e-2


# ------------------------------------------------------------------- on rendered frames
def test_known_pose_renders_are_recovered():
    rng = np.random.default_rng(5)
    scene = ArmScene(CAMERA, seed=5)
    errors = []
    for q in inside_poses(rng, 6):
        img = render_arm(MODEL, scene, q, rng)
        tracker = ArmTracker(MODEL, CAMERA)
        est = tracker.step(img, 0.0, initial_rad=q + np.radians(rng.uniform(-3, 3, 3)))
        if est.consistent:
            errors.append(np.degrees(np.abs(est.joints_rad - q)))
    assert len(errors) >= 5  # the fit says when it cannot be trusted; most poses are seen
    errors = np.array(errors)
    assert np.median(errors) < 0.5 and errors.max() < 2.0


def test_tracking_a_trajectory_and_the_automatic_start():
    rng = np.random.default_rng(7)
    scene = ArmScene(CAMERA, seed=7)
    arm = SimulatedArm(MODEL, random_trajectory(MODEL, rng, 10.0))
    tracker = ArmTracker(MODEL, CAMERA)  # no initial estimate: the search finds the arm
    err, trusted = [], []
    for i in range(90):
        q = arm.joints_at(i / 30)
        est = tracker.step(render_arm(MODEL, scene, q, rng), i / 30)
        err.append(np.degrees(est.joints_rad - q))
        trusted.append(est.consistent)
    err, trusted = np.array(err), np.array(trusted)
    assert trusted[0] and trusted.mean() > 0.9
    assert np.sqrt((err[trusted] ** 2).mean(axis=0)).max() < 1.0
    # the search alone, on one frame of a pose nobody gave
    q = arm.joints_at(0.0)
    starts = initialise(MODEL, CAMERA, render_arm(MODEL, scene, q, rng))
    assert min(np.abs(s - q).max() for s in starts) < math.radians(8)


def test_calibration_from_the_chessboard():
    # from several places around the table: whichever corner OpenCV starts from, the
    # calibrated pose is the camera's
    for eye in ([1.25, -0.95, 0.75], [0.2, -1.4, 0.9], [1.5, 0.3, 1.0], [-0.6, -1.2, 0.8]):
        camera = look_at_camera(eye, [0.3, -0.2, 0.1], 560.0)
        scene = ArmScene(camera, seed=1)
        img = render_arm(MODEL, scene, MODEL.park_rad, np.random.default_rng(1))
        cam = camera_from_chessboard(img, camera.K, BOARD_INNER, board_points_base())
        dT = cam.T_cam_base @ np.linalg.inv(camera.T_cam_base)
        angle = math.degrees(math.acos(min(1.0, (np.trace(dT[:3, :3]) - 1) / 2)))
        # (with the board drawn half a texel off, and a fixed sub-pixel window, this was
        # up to 0.5 degrees and 15 mm off)
        assert angle < 0.15 and np.linalg.norm(dT[:3, 3]) < 0.004, (eye, angle, dT[:3, 3])
    with pytest.raises(CalibrationError):
        camera_from_chessboard(
            np.full((480, 640), 90, np.uint8), CAMERA.K, BOARD_INNER, board_points_base()
        )


# ------------------------------------------------------------------ the envelope monitor
class Recorder:
    def __init__(self):
        self.stops = []

    def stop(self, t_s):
        self.stops.append(t_s)


def estimate(q, status="tracking"):
    return ArmEstimate(np.asarray(q, float), status, 1.0, 0.5, 10, 2, 3, 2)


def test_envelope_exit_raises_a_fault_and_offers_the_right_recovery():
    machine = Recorder()
    mon = EnvelopeMonitor(MODEL, machine=machine)
    env = mon.envelope
    good = [np.radians([10.0, 40, -60]), np.radians([20.0, 45, -62])]
    for i, q in enumerate(good):
        assert mon.observe(i * 0.1, estimate(q)) is None
    # an untrusted estimate, inside, is not a recovery candidate; one outside is no fault
    assert mon.observe(0.2, estimate(np.radians([30.0, 50, -64]), "uncertain")) is None
    assert mon.observe(0.25, estimate(np.radians([170.0, 40, -60]), "uncertain")) is None
    assert machine.stops == []
    waist_hi = math.degrees(env.joint_limits_rad[0, 1])
    out = np.radians([waist_hi + 3, 45, -62])
    event = mon.observe(0.3, estimate(out))
    assert event is not None and event.kind == "envelope" and event.stop_sent
    assert "waist" in event.reasons[0] and machine.stops == [0.3]
    assert np.allclose(event.recovery_rad, good[-1])
    # still outside: no new event, but the stop is sent again (nothing outside may move)
    assert mon.observe(0.4, estimate(out)) is None and machine.stops == [0.3, 0.4]
    assert np.allclose(mon.recovery_position(), good[-1])
    assert not mon.acknowledge()  # still outside
    # back inside (a later state): the recovery position stays the one before the fault
    later = np.radians([0.0, 30, -50])
    mon.observe(0.5, estimate(later))
    assert np.allclose(mon.recovery_position(), good[-1])
    # a second exit while the first fault is latched is a new event and a new stop
    low = np.radians([0.0, 45, -62])
    low[1] = env.joint_limits_rad[1, 0] - math.radians(2)
    second = mon.observe(0.6, estimate(low))
    assert second is not None and machine.stops[-1] == 0.6 and len(mon.faults) == 2
    # acknowledging needs the latest estimate trusted and inside
    mon.observe(0.7, estimate(later))
    mon.observe(0.8, estimate(out, "uncertain"))
    assert not mon.acknowledge()
    mon.observe(0.9, estimate(later))
    assert mon.acknowledge() and mon.snapshot().status == "watching"
    assert np.allclose(mon.recovery_position(), later)  # no fault: the latest good state


def test_the_envelope_sees_what_the_tracker_can_report():
    env = Envelope.from_model(MODEL)
    low = np.radians([0.0, -15, -10])  # the end effector below the table
    assert end_effector_m(MODEL, low)[2] < env.keep_in_lo_m[2]
    assert any("keep-in" in r for r in env.violations(MODEL, low))
    assert env.violations(MODEL, [math.nan, 0.5, -1.0])  # not a number is not inside
    doc = json.loads((ARM_DIR / "three_joint.json").read_text())
    del doc["envelope"]["joint_limits_deg"]  # the joints' own limits, 2 degrees in
    no_env = Envelope.from_model(load_arm_model_from(doc))
    hard = np.array([j.limits_rad for j in MODEL.joints])
    assert np.all(no_env.joint_limits_rad[:, 0] > hard[:, 0])
    assert np.all(no_env.joint_limits_rad[:, 1] < hard[:, 1])
    doc["envelope"]["joint_limits_deg"] = [[-160, 160], [-20, 110], [-150, 0]]  # at the stops
    with pytest.raises(ValueError, match="inside the joints"):
        Envelope.from_model(load_arm_model_from(doc))


def load_arm_model_from(doc):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "arm.json"
        p.write_text(json.dumps(doc))
        return load_arm_model(p)


def test_losing_sight_of_the_arm_stops_it():
    machine = Recorder()
    mon = EnvelopeMonitor(MODEL, machine=machine, max_blind_s=1.0)
    q = np.radians([10.0, 40, -60])
    mon.observe(0.0, estimate(q))
    for i in range(1, 10):  # 0.9 s without a trusted estimate: still watching
        assert mon.observe(i * 0.1, estimate(q, "uncertain")) is None
    assert machine.stops == []
    event = mon.observe(1.1, estimate(q, "uncertain"))
    assert event is not None and event.kind == "blind" and machine.stops == [1.1]
    assert mon.observe(1.2, estimate(q, "uncertain")) is None and machine.stops[-1] == 1.2
    assert np.allclose(event.recovery_rad, q)


def test_a_recovery_move_may_come_back_in_but_not_go_further_out():
    machine = Recorder()
    mon = EnvelopeMonitor(MODEL, machine=machine)
    hi = mon.envelope.joint_limits_rad[0, 1]
    mon.observe(0.0, estimate([hi - 0.2, 0.7, -1.0]))
    mon.observe(0.1, estimate([hi + 0.05, 0.7, -1.0]))
    assert machine.stops == [0.1]
    rec = mon.begin_recovery()
    assert rec is not None and rec[0] == pytest.approx(hi - 0.2)
    mon.observe(0.2, estimate([hi + 0.03, 0.7, -1.0]))  # on its way back: outside, no stop
    assert machine.stops == [0.1]
    mon.observe(0.3, estimate([hi + 0.05 + math.radians(2), 0.7, -1.0]))  # further out
    assert machine.stops[-1] == 0.3


def test_a_stop_stops_the_simulated_arm_even_during_a_move():
    arm = SimulatedArm(MODEL, random_trajectory(MODEL, np.random.default_rng(1), 10.0))
    arm.move_to(np.radians([100.0, 80, -30]), 0.0)
    arm.stop(0.5)
    held = arm.joints_at(0.5)
    assert np.allclose(arm.joints_at(3.0), held) and arm.stopped_at_s == 0.5


def test_a_simulated_excursion_is_caught_within_a_frame_and_the_arm_stops():
    rng = np.random.default_rng(21)
    scene = ArmScene(CAMERA, seed=21)
    traj = random_trajectory(MODEL, rng, 8.0, excursions=1)
    arm = SimulatedArm(MODEL, traj)
    tracker = ArmTracker(MODEL, CAMERA)
    mon = EnvelopeMonitor(MODEL, machine=arm)
    # when the trajectory, unstopped, leaves the envelope
    first_out = next(i for i in range(240) if mon.envelope.violations(MODEL, traj.at(i / 30)))
    fault = None
    for i in range(240):
        t = i / 30
        q = arm.joints_at(t)
        if mon.observe(t, tracker.step(render_arm(MODEL, scene, q, rng), t)) is not None:
            fault = i
            break
    assert fault is not None
    # within a frame either side: one frame early is the estimate's own error at the line
    assert first_out - 1 <= fault <= first_out + 1
    assert arm.stopped_at_s == pytest.approx(fault / 30)
    held = arm.joints_at(fault / 30 + 1.0)
    assert np.allclose(held, arm.joints_at(fault / 30 + 2.0))  # it stays stopped
    rec = mon.recovery_position()
    assert rec is not None and mon.envelope.contains(MODEL, rec, math.radians(1.5), 0.015)
    # the recovery position is where the arm really was before the exit: a trusted state
    # from the plan's first frames up to the fault, not the stopped arm's later pose
    plan = np.array([traj.at(i / 30) for i in range(fault)])
    assert np.degrees(np.abs(plan - rec).max(axis=1).min()) < 2.0


def test_the_renderer_fills_the_pixels_whose_centres_are_inside_a_face():
    """cv2.fillPoly also fills pixels up to half a pixel outside a polygon: drawn as it
    was, every face of the arm came out about half a pixel fatter than its model. Over
    random rectangles, the drawn area less the area of pixel centres inside, per unit of
    perimeter, is the mean outward offset of the drawn edges (px)."""
    import cv2

    from drivers.sim.arm import _pixel_centres_inside

    def filled(px):
        mask = np.zeros((80, 80), np.uint8)
        cv2.fillPoly(mask, [np.round(px * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        return mask.astype(bool)

    v, u = np.mgrid[0:80, 0:80]
    naive, fixed = [], []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        c, a = rng.uniform(30, 50, 2), rng.uniform(0, math.pi)
        hx, hy = rng.uniform(6, 18, 2)
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        poly = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]) @ R.T + c
        local = (np.stack([u, v], axis=-1) - c) @ R  # pixel centres in the rectangle's frame
        inside = np.count_nonzero((np.abs(local[..., 0]) < hx) & (np.abs(local[..., 1]) < hy))
        perimeter = 4 * (hx + hy)
        naive.append((np.count_nonzero(filled(poly)) - inside) / perimeter)
        fixed.append((np.count_nonzero(filled(_pixel_centres_inside(poly))) - inside) / perimeter)
    assert np.mean(naive) > 0.3  # the old drawing
    assert abs(np.mean(fixed)) < 0.05, np.mean(fixed)
