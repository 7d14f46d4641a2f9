"""The template tracker: normalised-correlation search, then affine inverse-compositional
SSD refinement, in a virtual perspective view of the omnicam image (the paper's tracker).

All work happens in the view's pixel frame. The template is sampled on a grid of at
most `template_px` samples a side; the warp W maps template coordinates (centred, in
samples) to view pixels: W(x) = A x + b. Each cycle:
1. a constant-velocity Kalman filter on the direction (and the vehicle's yaw rate, when
   given) predicts where the template is; the warp is moved there;
2. when the window nears the view's edge, or the template reaches MAX_OFF_AXIS_DEG off
   the view's axis, the track moves to the bank view nearest the target through the
   homography between the two views (view transfer);
3. only the view window around the prediction is remapped from the disc, after
   blooming suppression of the disc rows that window reads;
4. correlation search of +-16 px (+-32 px while recovering) bootstraps the translation;
   while recovering, at the size the approach has grown it to since the last clean
   fix (CLEAN_RATIO), turned as a rolling body would have turned it
   (RECOVERY_TURNS_DEG), and every other frame where the turn at the loss would have
   carried it (coasting), its size in angles kept there;
5. `affine_iterations` inverse-compositional updates (Hessian once per template);
6. loss detection: the result is rejected when the variance-normalised residual is
   above 1, rises faster than a set rate, the correlation is under rho_min, or the
   alignment reshaped the warp more than a frame can; a rejected match gets a second
   look without the columns (or rows) an occluder covers (occluder.py), and so does a
   passing one that is not clean (BAND_MAX_LEFT); a match is never claimed while an
   occluder covers the designated centre, nor a box whose shape is far from the first
   box's (MAX_ASPECT), nor a re-lock that fits worse than the target did;
7. a rejected frame keeps the prediction; after RECOVERY_SWEEP_AFTER_S the four 20 deg
   sectors beside it are searched as well (to +-50 deg: the look-alike scan's reach; the
   recovery's own search covers the one about the prediction), and after
   `recover_for_s` without success the tracker searches 360 deg in 20 deg sectors
   with the vehicle stopped (wide search), then gives up (lost);
8. the template is re-cut at its reference size, centred on the designated point, when
   its size changes by more than SRmax (either way) or its shape drifts too far, never
   from a patch that matches worse than RESHAPE_MAX_RESIDUAL or from a fix that is not
   clean; in noisy frames the template is the mean of its cut and the next clean
   aligned patches (AVERAGE_FRAMES);
9. at each re-cut and every DRIFT_EVERY frames, once the box has grown, the first
   template is aligned over the whole designated box by a homography of its own
   coordinates (P), which takes out the drift in shape that the re-cuts carry and
   follows a box seen obliquely (Matthews, Ishikawa & Baker's template-update
   correction). The designated box is then W(A D S P S^-1 x): the tracked affine warp,
   the re-cuts' D, and P in the first template's coordinates normalised by S.
"""

from __future__ import annotations

import itertools
import math
import statistics
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from tracking.cameras import Camera
from tracking.errors import TrackingError
from tracking.frames import ray_to_direction, wrap_angle_rad
from tracking.kalman import DirectionFilter
from tracking.template.blooming import (
    GLOW_REACH_PX,
    Band,
    find_bloomed_columns,
    suppress_blooming,
)
from tracking.template.drift import FirstTemplate, modest
from tracking.template.noise import noise_share
from tracking.template.occluder import MAX_OCCLUDED, find_occluder, occluder_mask
from tracking.template.warp import (
    affine_shape,
    box_size,
    centred_corners,
    clearance,
    compose_inverse,
    cosine,
    lowpass,
    mean_square,
    normalised_error,
    peak,
    sample_affine,
    shape_step,
    turned,
)
from tracking.template.wide_search import SWEEP_FRAMES, WideSearch
from tracking.views import (
    ViewBank,
    ViewLUT,
    VirtualView,
    apply_homography,
    view_transfer_homography,
)

TRACKING, RECOVERING, WIDE_SEARCH, LOST = "tracking", "recovering", "wide search", "lost"
CUT, NO_CUT, REFUSED = "cut", "no cut", "refused"  # what a re-cut did
DRIFT_EVERY = 5  # tracked frames between drift corrections (besides each re-cut)
DRIFT_MIN_SEEN = 0.6  # of the first template's samples in the view, for a correction
LOOKALIKE_EVERY = 25  # tracked frames between scans for look-alikes about the target
LOOKALIKE_DEG = 3.0  # a re-lock this near where a look-alike should be is the look-alike
LOOKALIKE_MEMORY_S = 6.0  # one unseen by a scan (hidden, say) is remembered this long
MIN_TRUSTED = 0.25  # of a template's samples, the share that must be the camera's own
# a body that rolled while the target was hidden turns it in the view: each recovery frame
# tries one of these turns (deg) beside the held one; 12 deg steps leave at most 6 deg for
# the correlation, which holds, and the alignment takes the rest
RECOVERY_TURNS_DEG = (12.0, -12.0, 24.0, -24.0)
TURN_MARGIN = 0.03  # a turned peak must beat the held one by this: ground vehicles hardly roll
# an occluder across part of the target (occluder.py): the rest must match on its
# own, and never with the designated centre hidden (what the operator chose must be seen)
OCCLUDER_MIN_CORRELATION = 0.5  # the search's peak that is worth the second look
HALF_MIN_CORRELATION = 0.7  # a half of the template's peak that is worth a start there
# what is left beside an occluder must match as well as a whole target does: a half-seen
# look-alike or a misalignment matches at rho 0.8 over a part chosen to fit
OCCLUDED_MIN_CORRELATION = 0.9
# a fit that passed is taken about a band only when that leaves at most this share of its
# residual: an occluder's columns carry most of it (what remains is the target's noise),
# a thin bright feature a little misaligned carries about half
BAND_MAX_LEFT = 1.0 / 3.0
CENTRE_CHECK_RESIDUAL = 0.15  # a match this poor is checked for a band over its centre
COAST_MIN_RATE_DEG_S = 3.0  # slower than this, the held prediction is as good a guess
# ||A_from^-1 A - I|| (Frobenius): 18 % in size, 10 deg of turn or 0.25 of skew in a frame
MAX_SHAPE_STEP = 0.25
BIG_STEP_MAX_RESIDUAL = 0.1  # ... unless the reshaped warp fits this well
# a patch that matches worse than this (something across it) is neither cut as the new
# template nor lets the first template correct the box: either would carry what is across
RESHAPE_MAX_RESIDUAL = 0.3
# a patch fitted at a residual of at least this goes into the template in no way (neither
# re-cut nor averaged) when the first template's error over the designated box has an
# occluder's band over at least FIRST_BAND_SHARE of its columns (rows): see
# FirstTemplate.occluded_share. Under it the fit is clean enough that nothing is arriving
# (and the look, a render of the whole box, is saved: 0.05 and 0 gave the same TUNE
# figures); nor over RESHAPE_MAX_RESIDUAL, where no re-cut is made and the averaging goes
# on as it was (refusing it there too: pole_weave_rocket false lock 0.009 -> 0.026). A
# share of 0.1 to 0.15 gave the same figures; any band refused the updates a close target
# and a blurred turn need (quad_pole_rocket 0.845 -> 0.696, turn_blur_astronaut 1.0 ->
# 0.834), and 0.2 let a crate be taken in (pole_weave_rocket, false lock 0.74)
FIRST_CHECK_RESIDUAL = 0.1
FIRST_BAND_SHARE = 0.125
# a fix is clean when its residual is within this of the recent clean ones (ratio x their
# median + margin): one above it has something new across the target (an occluder
# arriving), which shrinks or shifts the fit; its size neither measures the approach nor
# sizes the search after a loss, and its patch is no template
CLEAN_RATIO = 2.0
CLEAN_MARGIN = 0.05
# a match under rho_min is kept within this of the correlation that the last second's
# clean residual r caps a true match at (see _noisy_match); under rho_min only where r is
# over 0.1 (noisy frames: AVERAGE_MIN_RESIDUAL), so clean scenes keep rho_min as it is
NOISE_RHO_MARGIN = 0.15
NOISE_RELOCK_MARGIN = 0.08  # ... while recovering
NOISE_MIN_FIXES = 5  # ... measured on this many of the last second's clean fixes at least
NOISE_MIN_RATIO = 0.5  # ... and not in a box of under this part of their noise share
NOISE_MAX_LOUDER = 4.0  # ... and r grown for a noisier box by this factor at most
NOISE_MIN_CORRELATION = 0.5  # ... and never under this
NOISE_MIN_SHARE = 0.01  # the least noise share a reference is taken at (a clean scene's)
NOISE_MEMORY_S = 3.0  # the noise measured before a loss stands this long
# a template reaching this far off its view's axis (deg, at its farthest corner; a bank
# view's half field is 40 deg) is moved to the bank view nearest it: a pinhole view
# magnifies toward its edges, and bends a large template there beyond an affine warp
MAX_OFF_AXIS_DEG = 34.0
OFF_AXIS_MARGIN_DEG = 5.0  # ... when that view holds it this much nearer its axis
# the designated box's aspect (in angles) against the first box's: a target seen this
# much more obliquely is a box collapsing onto something else (a pole passing close), not
# the target; past the first bound it is not cut again, past the second it is a loss
RECUT_MAX_ASPECT = 1.5
MAX_ASPECT = 2.5
MAX_SEARCH_SAMPLES = 96  # a search's reach, in template samples
# while recovering, the aligned fit's correlation counts (beside the search's) only for a
# fit this good, or as good as the clean fits were before the loss
REACQUIRE_MAX_RESIDUAL = 0.3
RECOVERY_SWEEP_AFTER_S = 0.5  # recovering this long, the wide search's sweep runs as well
RECOVERY_SWEEP_SECTORS = 5  # ... over the sectors nearest the target (0, +-20, +-40 deg
# centres: +-50 deg at wide_sector_deg = 20)
RECOVERY_SWEEP_FRAMES = 2  # ... the start's each frame, the others over this many frames
SCAN_TABLES_KEEP_DEG = 1.0  # the look-alike scan's sector tables serve while it moved less
SECTOR_SCAN_S = 4.0  # the look-alike scan searches the sectors beside the target this often
WIDE_MIN_CORRELATION = 0.6  # a wide search's peak worth aligning (then as a re-lock: above)
# ... aligned from the template's size and from these times it, the best fit kept: a
# target the vehicle neared (or left) while it was hidden, 1.3 times the template's size,
# is too big a step from the template's own to pass for one frame's
SWEEP_SCALES = (1.0, 1.3, 1.0 / 1.3)
SEEN_PART_FITS = 5  # a re-lock's fit to the part an occluder leaves seen: alignments at most
RECUT_OFF_AXIS_DEG = 25.0  # a template cut this far off axis is cut again in a new view
AVERAGE_FRAMES = 8  # in noisy frames, the mean of the cut and the next clean aligned patches
AVERAGE_MIN_RESIDUAL = 0.1  # ... where the clean fixes' residual is this noisy


@dataclass(frozen=True)
class TrackerParams:
    template_px: int = 40  # largest template side, in samples
    search_radius_px: int = 16  # correlation search, +- view pixels
    recovery_radius_px: int = 32  # while recovering (doubled after the first miss)
    affine_iterations: int = 10
    max_residual: float = 1.0  # variance-normalised SSD per sample
    max_residual_rise_per_s: float = 8.0  # faster rises are a loss
    min_correlation: float = 0.8  # rho_min of the correlation search
    edge_margin_px: float = 8.0  # transfer views when the window comes this close to the edge
    recover_for_s: float = 2.0  # recovering this long: wide search
    # sizes tried about the predicted one while recovering: steps of 7 % either way let a
    # half-hidden target pass the acceptance test (measured on occlusion); the prediction alone
    recovery_scales: tuple[float, ...] = (1.0,)
    wide_search_for_s: float = 4.0  # then lost
    wide_sector_deg: float = 20.0
    wide_near_deg: float = 6.0  # a wide-search peak this near the prediction comes first
    max_growth: float = 0.3  # SRmax: relative size change (either way) that re-cuts
    max_total_growth: float = 50.0  # SAmax: against the first template
    max_rotation_deg: float = 12.0  # shape drift that re-cuts
    max_skew: float = 0.15
    max_aspect_change: float = 0.3
    suppress_blooming: bool = True
    predict: bool = True
    correct_drift: bool = True  # align the first template over the grown box now and then
    aligner: str = "ic"  # "ic": inverse compositional (ours); "ecc": cv2.findTransformECC


@dataclass(frozen=True, eq=False)
class TrackState:
    """What the tracker believes after one frame. Angles in radians, vehicle frame."""

    status: str
    stamp_s: float
    azimuth_rad: float
    elevation_rad: float
    corners_rad: np.ndarray = field(repr=False)  # (4, 2) az, el: TL, TR, BR, BL
    corners_view_px: np.ndarray = field(repr=False)  # (4, 2) designated box in `view`
    search_box_view_px: tuple[float, float, float, float]  # x0, y0, x1, y1
    view: VirtualView
    residual: float
    correlation: float
    template_size_px: tuple[float, float]  # width, height of the designated box, view px
    subtended_rad: float  # the larger angle across the designated box
    time_s: float  # this cycle's tracker time
    phase_s: tuple[float, float, float] = (0.0, 0.0, 0.0)  # view, search, affine

    @property
    def tracking(self) -> bool:
        return self.status == TRACKING


@dataclass(frozen=True)
class SizeEvent:
    stamp_s: float
    width_px: float
    height_px: float
    event: str  # "start", "grew", "shrank", "shape", "view", "sample"


class TemplateTracker:
    """Tracks one template designated in a virtual view of the camera image."""

    def __init__(
        self, camera: Camera, params: TrackerParams | None = None, bank: ViewBank | None = None
    ) -> None:
        self.camera = camera
        self.params = params or TrackerParams()
        self.bank = bank
        self.lut: ViewLUT | None = None
        self.state: TrackState | None = None
        self.transfers = 0
        self.recuts = 0
        self.size_history: list[SizeEvent] = []

    # ----------------------------------------------------------------- start
    def start(self, image: np.ndarray, lut: ViewLUT, box_xywh, stamp_s: float = 0.0) -> TrackState:
        """Cut the template from box [x, y, w, h] (view pixels) of `lut`'s view of image."""
        x, y, w, h = (float(v) for v in box_xywh)
        view = lut.view
        if not all(math.isfinite(v) for v in (x, y, w, h)) or w < 4 or h < 4:
            raise TrackingError(f"template box must be finite and at least 4x4 px, got {box_xywh}")
        if x < 0 or y < 0 or x + w > view.width - 1 or y + h > view.height - 1:
            raise TrackingError(
                f"template box {box_xywh} is not inside the {view.width}x{view.height} view"
            )
        p = self.params
        scale = max(1.0, max(w, h) / (p.template_px - 1))
        self.n = (int(round(w / scale)) + 1, int(round(h / scale)) + 1)
        self.half = np.array([w / (2 * scale), h / (2 * scale)])
        self.lut = lut
        self.ref_scale = scale
        self.D = np.eye(2)  # current template coordinates -> the designated template's
        self.A = np.eye(2) * scale
        self.b = np.array([x + w / 2, y + h / 2])
        self._image_shape = image.shape[:2]
        image = self._debloomed(image, None, self._window_rect(2))
        roi, origin = self._roi(image, pad=2)
        self._cut_template(lowpass(roi, scale), origin)
        trust = self._trust(self._window_rect(2))
        if trust is not None:  # bloom over the designated box: its invented samples
            nx, ny = self.n
            self._T_trust = (sample_affine(trust, origin, self.A, self.b, nx, ny) > 0.5).reshape(-1)
        xs, ys = self._grid()
        self._first = FirstTemplate.of(self.T, *self._gxy, xs, ys, float(max(self.half)))
        self._set_P(np.eye(3))  # projective part of the designated box (drift correction)
        self.drift_corrections = 0
        self._since_drift = 0
        self.first_size = self._designated_size()
        self.size_history = [SizeEvent(stamp_s, *self.first_size, "start")]
        self._last_good_s = stamp_s
        self._last_seen_s = stamp_s  # seen, claimed or not (its centre hidden)
        self._last_residual = (0.0, stamp_s)
        az, el = ray_to_direction(view.pixel_to_ray(self.b))
        self.kf = DirectionFilter(float(az), float(el), stamp_s)
        self._wide: WideSearch | None = None
        self._scan_tables: tuple | None = None  # ((az, el, scale), tables) of the last scan
        self._sector_scan_s = -math.inf  # when the look-alike scan last searched the sectors
        self._sweep_rho = 0.0  # the last sweep's candidate's peak (or its best)
        self._sweep_residual = math.inf  # ... and the candidate's fit, when it re-locked
        self._lookalikes: list[tuple[float, float, float]] = []  # d az, d el rad; seen at s
        self._since_scan = LOOKALIKE_EVERY  # scan on the first tracked frame
        self._now = stamp_s
        self._misses = 0
        self._coast = (0.0, 0.0, 0.0)  # az, el rates (rad/s) at the last loss, its stamp (s)
        self._a_hist: list[tuple[float, np.ndarray]] = []  # accepted warps since the last cut
        self._sizes: list[tuple[float, float]] = []  # (stamp, log of the box's angles), recent
        # (stamp, residual, the box's noise share: noise.py, NaN if not measured) of the
        # clean fixes
        self._residuals: list[tuple[float, float, float]] = []
        self._image: np.ndarray | None = None  # this frame's camera image (debloomed)
        self._frame_noise: float | None = None  # its noise share (noise.py), once measured
        self._bar_noise = math.nan  # the median over the clean fixes that made the bar
        self._clean = (stamp_s, self._log_size())  # the last clean fix: stamp, log size
        w, h = self._box_angles()
        self._first_log_aspect = math.log(w / h)
        self._last_bar = math.inf  # the last clean bar there was (none yet: any)
        self._loss_bar = math.inf  # ... when the target was last lost
        self._part_fix = False  # whether the last fix was over a part (_fit_seen_part)
        # the last bar made of NOISE_MIN_FIXES clean fixes or more, and their noise
        self._noise_ref = (math.inf, math.nan, -math.inf)  # (when measured, s)
        self.status = TRACKING
        self.state = self._state(TRACKING, stamp_s, 0.0, 1.0, 0.0, self._window_box())
        return self.state

    def _cut_template(self, roi: np.ndarray, origin: np.ndarray) -> None:
        """Sample the template at the current warp; precompute its steepest descent images."""
        nx, ny = self.n
        # template with a one-sample border, for central-difference gradients
        T = self._sample(roi, origin, nx + 2, ny + 2).astype(np.float64)
        self._set_template(T)
        self._T_mean, self._T_frames = T, 1
        core = T[1:-1, 1:-1]
        self._T_level = (float(core.mean()), float(core.std()))  # the cut's grey levels
        self._T_trust: np.ndarray | None = None  # (n,) False where the cut was invented
        self.cut_size = self._axis_scales()
        # the view the template was cut in, and how far off its axis (a track in another
        # view then calls for a new cut: see _maybe_recut)
        self._cut_view = self.lut.view
        self._cut_off_axis = _off_axis_rad(self._window_extent(0.0), self.lut.view)

    def _average_template(
        self, roi: np.ndarray, origin: np.ndarray, image: np.ndarray, residual: float
    ) -> None:
        """A template cut from one frame holds that frame's noise, and matches the next
        noisy frame the worse for it: in noisy frames (the clean fixes' residual at least
        AVERAGE_MIN_RESIDUAL), the template becomes the mean of its cut and the next clean
        aligned patches, AVERAGE_FRAMES in all, each brought to the cut's grey levels (a
        frame of high gain would outweigh the others); not a patch (fitted at `residual`)
        that the first template sees something across, in the camera `image`."""
        if self._T_frames >= AVERAGE_FRAMES:
            return
        recent = [r for _, r, _ in self._residuals]
        if not recent or statistics.median(recent) < AVERAGE_MIN_RESIDUAL:
            # frames this clean gain nothing, and every patch added carries its alignment's
            # error into the template (a turn's blur biases it the turn's way)
            return
        if self._first_sees_occluder(image, residual):
            return
        nx, ny = self.n
        patch = self._sample(roi, origin, nx + 2, ny + 2).astype(np.float64)
        core = patch[1:-1, 1:-1]
        mean, std = self._T_level  # each patch at the cut's level: every frame weighs alike
        patch = (patch - core.mean()) * (std / max(float(core.std()), 1e-6)) + mean
        k = self._T_frames
        mean = (self._T_mean * k + patch) / (k + 1)
        try:
            self._set_template(mean)
        except TrackingError:
            return  # keep the template it had
        self._T_mean, self._T_frames = mean, k + 1

    def _set_template(self, T: np.ndarray) -> None:
        """The template from its samples with a one-sample border (grey levels), its
        steepest descent images and the alignment's step precomputed."""
        core = T[1:-1, 1:-1]
        Tn = (T - core.mean()) / max(core.std(), 1e-6)  # normalised as the core is
        gx = (Tn[1:-1, 2:] - Tn[1:-1, :-2]) / 2
        gy = (Tn[2:, 1:-1] - Tn[:-2, 1:-1]) / 2
        xs, ys = self._grid()
        sd = np.stack([gx * xs, gy * xs, gx * ys, gy * ys, gx, gy], axis=-1).reshape(-1, 6)
        Hm = sd.T @ sd
        if core.std() < 2.0 or np.linalg.cond(Hm) > 1e10:
            raise TrackingError("template has too little texture to track")
        self._gxy = (gx, gy)
        self.T = ((core - core.mean()) / max(core.std(), 1e-6)).astype(np.float32)
        self.T_u8 = np.clip(core, 0, 255).astype(np.float32)
        self._sd = sd  # (n, 6): for the weighted alignment (bloom over the window)
        self.step = np.linalg.inv(Hm) @ sd.T  # (6, n): the parameter step per unit error
        # the step of a normalised error ((w - mean) / std - T) is
        # (step @ w - mean * step_sum) / std - step_T: no error image per iteration
        self._step_sum = self.step.sum(axis=1)
        self._step_T = self.step @ self.T.reshape(-1)

    def _grid(self) -> tuple[np.ndarray, np.ndarray]:
        nx, ny = self.n
        xs = np.arange(nx) - (nx - 1) / 2.0
        ys = np.arange(ny) - (ny - 1) / 2.0
        return np.meshgrid(xs, ys)

    # ------------------------------------------------------------- per frame
    def update(
        self,
        image: np.ndarray,
        stamp_s: float,
        yaw_rate_rad_s: float | None = None,
        bands: list[Band] | None = None,
    ) -> TrackState:
        """Track into a new camera image; returns (and keeps) the new state.

        yaw_rate_rad_s: the vehicle's yaw rate, when known (feeds the prediction).
        bands: bloomed columns already found in this image (several trackers share them).
        """
        if self.lut is None:
            raise RuntimeError("start() the tracker before update()")
        if self.status == LOST:
            self.state = self._state(LOST, stamp_s, math.inf, 0.0, 0.0, self._window_box())
            return self.state
        t0 = time.perf_counter()
        self._now = stamp_s
        p = self.params
        if p.predict:
            az, el = self.kf.predict(stamp_s, yaw_rate_rad_s)
            pred = self.lut.view.direction_to_pixel_fast(az, el)
            if pred is not None:
                self.b = np.array(pred)
        if self.status == WIDE_SEARCH:
            # near the prediction first (a target that reappears where the motion put
            # it, grown as the approach goes on), then the sweep all around
            state = self._track_locally(image, stamp_s, bands, t0)
            if state.status == TRACKING:
                return state
            return self._wide_search(image, stamp_s, bands, t0)
        self._maybe_transfer()
        state = self._track_locally(image, stamp_s, bands, t0)
        if (
            state.status == RECOVERING
            and stamp_s - max(self._last_good_s, self._last_seen_s) > RECOVERY_SWEEP_AFTER_S
        ):
            # hidden this long, it may have been carried beyond the recovery's reach (a
            # turn begun behind the occluder, with the coasting guess on the motion
            # before): the sweep too, the vehicle still on its way at half speed, about
            # the prediction as it moves (the look-alike scan's reach is about it)
            if self._wide is not None and self._off_sweep_start() > math.radians(
                self.params.wide_sector_deg / 2
            ):
                self._wide = None
            if self._sweep(image, stamp_s, bands):
                status = TRACKING
            else:
                status = RECOVERING
            self.status = status
            self.state = self._state(
                status,
                stamp_s,
                state.residual if status == RECOVERING else self._sweep_residual,
                state.correlation if status == RECOVERING else self._sweep_rho,
                time.perf_counter() - t0,
                self._window_box(),
            )
        return self.state

    def _track_locally(self, image, stamp_s: float, bands, t0: float) -> TrackState:
        """The correlation search about the prediction, the affine alignment and the
        acceptance test; the state after it."""
        p = self.params
        A0, b0, lut0, hist0 = self.A.copy(), self.b.copy(), self.lut, self._a_hist
        scales, turns = (1.0,), (0.0,)
        if self.status == TRACKING:
            radius = p.search_radius_px
        else:  # the paper's +-32 px first; then wider, for jolts (a curb) that throw it further
            self._misses += 1
            radius = p.recovery_radius_px * (1 if self._misses <= 1 else 2)
            # the size it has grown to since the last clean fix (the fixes after it, as an
            # occluder arrived, shrank the warp)
            t_clean, g_clean = self._clean
            grown = self._growth_per_s() * (stamp_s - t_clean)
            if self._misses % 4 >= 2:
                # every other pair of misses at the size it had then: a rate measured on
                # fits that were going wrong (a pole creeping in) runs away over seconds
                grown = 0.0
            g = g_clean + grown - self._log_size()
            self.A = A0 * math.exp(max(-1.0, min(1.0, g)))
            scales = p.recovery_scales
            turn = RECOVERY_TURNS_DEG[(self._misses - 1) // 2 % len(RECOVERY_TURNS_DEG)]
            turns = (0.0, math.radians(turn))
            if self._misses % 2 == 0:
                self._coast_guess(stamp_s)
        scale = self._scale()
        R = self._search_samples(scale * min(scales), radius)
        rect = self._turned_window_rect(R + 2, turns)
        self._image_shape = image.shape[:2]
        image = self._debloomed(image, bands, rect)
        raw, origin = self._roi_rect(image, rect)
        roi = lowpass(raw, scale)
        self._image, self._frame_noise = image, None
        trust = self._trust(rect)
        t1 = time.perf_counter()
        avoid = self._lookalike_pixels() if self.status != TRACKING else []
        A_pre, b_pre = self.A.copy(), self.b.copy()  # the prediction, in the roi's view
        rho, A_best, shift = self._search(roi, origin, radius, scales, avoid, turns)
        self.A = A_best
        self.b = self.b + self.A @ shift
        A_searched, b_searched, rho_search = self.A.copy(), self.b.copy(), rho
        t2 = time.perf_counter()
        if trust is None and self._T_trust is None:
            residual = self._refine(roi, origin)
        else:  # bloom over the window or the template: what it hid counts for nothing
            residual, rho = self._refine_weighted(roi, origin, trust)
        r_prev, s_prev = self._last_residual
        rising = (residual - r_prev) / max(stamp_s - s_prev, 1e-3) > p.max_residual_rise_per_s
        if self.status != TRACKING:
            # the correlation where the alignment put it (unit-variance patches: SSD = 2 - 2 rho),
            # when better than the search's: a turned or resized target scores low at the
            # search's coarse warp. Only as good a fit as the target's were before the loss
            # (or REACQUIRE_MAX_RESIDUAL): a poorer one is something else, or the target
            # half behind what hid it
            if residual <= max(REACQUIRE_MAX_RESIDUAL, self._loss_bar):
                rho = max(rho, 1.0 - 0.5 * residual)
        bar = self._clean_bar(stamp_s)  # once a frame: a clean fix's residual at most
        ok = (
            (rho >= p.min_correlation or self._noisy_match(rho, residual, bar))
            and residual <= p.max_residual
            and not rising
            and self._sane(residual, A_searched, A_pre)
        )
        occluded = False
        rise_residual = None
        part_fix = False  # a fix over the part an occluder leaves seen (_fit_seen_part)
        hidden_centre = False  # matched where the target is, its centre behind something
        if (
            ok
            and trust is None
            and self._T_trust is None
            and residual > min(CENTRE_CHECK_RESIDUAL, bar)
        ):
            # matched, but not cleanly: is something across it (a pole creeping in pulls
            # the whole fit its way), or across its centre? (a bloom's band is the
            # bloom's business: the samples it invented count for nothing already). The fit
            # about the band is taken when the band carried most of the residual: columns
            # that only stand out a little are the target's own sharp detail misaligned
            band_now = self._occluder(roi, origin)
            bad, hidden_centre, share = band_now
            ok = not hidden_centre
            if bad is not None and share <= MAX_OCCLUDED and p.aligner == "ic":
                A_plain, b_plain = self.A, self.b
                rise_residual = residual  # the next frame's whole-template fit rises from this
                seen = self._around_occluder(roi, origin, trust, band_now)
                fits = (
                    seen is not None
                    and seen[1] >= OCCLUDED_MIN_CORRELATION
                    and self._sane(seen[0], A_searched, A_pre)
                )
                if fits and seen[0] <= BAND_MAX_LEFT * residual:
                    residual, rho, hidden_centre = seen
                    occluded = not hidden_centre
                    ok = occluded
                else:
                    if fits and hidden_centre and not seen[2]:
                        # a band over the centre at the plain fit only, which it did not
                        # carry (the target's own detail misaligned as the fit lags, a
                        # pole at its edge pulling it): no occluder at the centre
                        hidden_centre, ok = False, True
                    self.A, self.b = A_plain, b_plain
        elif not ok and rho_search >= OCCLUDER_MIN_CORRELATION and p.aligner == "ic":
            # from the search's peak, from each half's (an occluder over one half pulls
            # the whole template's peak off the target), then from the prediction
            A_plain, b_plain = self.A, self.b
            seen = None
            starts = [(A_searched, b_searched)]
            starts += self._half_peaks(roi, origin, A_searched, b_pre, radius, avoid)
            for A_start, b_start in starts + [(A_pre, b_pre)]:
                self.A, self.b = A_start.copy(), b_start.copy()
                seen = self._around_occluder(roi, origin, trust)
                if seen is not None and not seen[2]:
                    break  # a fit about the band that leaves the centre seen
                seen = None
            if seen is None and trust is None and (self.status != TRACKING or self._part_fix):
                # a re-lock, the target perhaps coming out from behind what hid it (or
                # the frame after one): the part seen, from the same starts
                for A_start, b_start in starts + [(A_pre, b_pre)]:
                    self.A, self.b = A_start.copy(), b_start.copy()
                    fit = self._fit_seen_part(roi, origin)
                    if (
                        fit is not None
                        and fit[1] >= OCCLUDED_MIN_CORRELATION
                        and (fit[0] - r_prev) / max(stamp_s - s_prev, 1e-3)
                        <= p.max_residual_rise_per_s
                        and self._sane(fit[0], A_start, A_pre)
                    ):
                        seen, rise_residual, part_fix = (fit[0], fit[1], False), fit[2], True
                        break
            if seen is None:
                self.A, self.b = A_plain, b_plain
            else:
                residual, rho, _ = seen
                rising = (residual - r_prev) / max(stamp_s - s_prev, 1e-3)
                ok = (
                    rho >= OCCLUDED_MIN_CORRELATION
                    and rising <= p.max_residual_rise_per_s
                    and self._sane(residual, A_start, A_pre)
                )
                occluded = ok
        t3 = time.perf_counter()
        if ok:
            # a fit about an occluder's band or a bloom's mask is over fewer samples:
            # its residual is no baseline for whole-template fits
            clean = trust is None and not occluded and self._is_clean(residual, stamp_s, bar)
            self._misses = 0
            self._a_hist.append((stamp_s, self.A.copy()))
            self._last_good_s = stamp_s
            self._last_residual = (residual if rise_residual is None else rise_residual, stamp_s)
            self._part_fix = part_fix
            status = TRACKING
            az, el = self.lut.view.pixel_to_direction_fast(*self.b)
            if self.status == TRACKING:
                self.kf.update(float(az), float(el))
            else:  # re-acquired: the jump since the last fix is no rate, start the filter again
                self.kf = DirectionFilter(float(az), float(el), stamp_s)
                self._wide = None  # (a sweep begun while recovering is about the old loss)

            if trust is not None or occluded or not clean or self.status != TRACKING:
                # no new template from a patch partly invented or partly hidden, or from a
                # fix that is not clean, nor from a re-acquisition's first frame (the next
                # frames confirm it or drop it)
                pass
            elif self._T_trust is not None:
                if residual <= RESHAPE_MAX_RESIDUAL:
                    self._recut_clean(raw, origin, stamp_s)
            else:
                cut = (
                    NO_CUT
                    if residual > RESHAPE_MAX_RESIDUAL
                    else self._maybe_recut(raw, roi, origin, stamp_s, image, residual)
                )
                if cut == NO_CUT:
                    self._average_template(roi, origin, image, residual)
                if cut != CUT:  # (refused: nothing of this patch goes into the template)
                    self._since_drift += 1
                    if self._since_drift >= DRIFT_EVERY:
                        self._since_drift = 0
                        self._correct_drift(image)
            if clean:
                self._note_size(stamp_s)
            self._since_scan += 1
            if self._since_scan >= LOOKALIKE_EVERY and self.status == TRACKING:
                self._since_scan = 0
                self._scan_lookalikes(image, stamp_s)
        elif hidden_centre:
            # not claimed (what the operator chose is not seen), but the target is there:
            # the prediction follows it (a turn reversing behind a pole), and the coasting
            # guess takes the motion seen last; the recovery's clock waits. Its place
            # only: a fit with something across its centre is pulled out of shape
            b_seen = self.b
            self.A, self.b = A_pre, b_pre
            self._move_to(b_seen)
            self._a_hist = hist0 if self.lut is lut0 else []  # (warps in lut0's pixels)
            az, el = self.lut.view.pixel_to_direction_fast(*self.b)
            self.kf.update(float(az), float(el))
            self._coast = (*self.kf.rates_rad_s, stamp_s)
            self._misses = 0
            self._last_seen_s = stamp_s
            self._wide = None  # (seen: a sweep begun before is about where it was)
            status = RECOVERING
        else:
            self.A, self.b, self.lut, self._a_hist = A0, b0, lut0, hist0
            if self.status == TRACKING:  # the motion at the loss, for the coasting guess
                # (rates at the loss, and when); a filter restarted at a re-lock a frame
                # ago has measured no rate yet: the motion at the loss before still holds
                rates = self.kf.rates_rad_s if self.kf.updates > 1 else self._coast[:2]
                self._coast = (*rates, stamp_s)
            self.kf.miss()
            status = RECOVERING
            if self.status == WIDE_SEARCH:
                status = WIDE_SEARCH  # the sweep goes on (its tables are kept)
            elif stamp_s - max(self._last_good_s, self._last_seen_s) > p.recover_for_s:
                status = WIDE_SEARCH
                if self._wide is not None:  # the recovery's sweep: its tables go on
                    self._wide.since_s, self._wide.next_sector = stamp_s, 0
        if self.status == TRACKING and status != TRACKING:
            # how well the target matched then: the last bar there was, when the last
            # second had no clean fix (a pole creeping in leaves none)
            self._loss_bar = bar if math.isfinite(bar) else self._last_bar
        self.status = status
        self.state = self._state(
            status,
            stamp_s,
            residual,
            float(rho),
            time.perf_counter() - t0,
            self._window_box(),
            (t1 - t0, t2 - t1, t3 - t2),
        )
        return self.state

    def _coast_guess(self, stamp_s: float) -> None:
        """Every other recovery frame, search where the target would be had it gone on
        moving as it did when lost (a turn goes on while the target is hidden; the filter
        itself holds still, since a wrong rate carries it away for good)."""
        az_rate, _, t0 = self._coast
        if abs(az_rate) < math.radians(COAST_MIN_RATE_DEG_S):
            return
        # from where the filter holds it now (the vehicle's own yaw, when given, moved it),
        # in azimuth only: a turn goes on; a rate in elevation (a pitch, a bump) does not
        az, el = self.kf.direction
        px = self.lut.view.direction_to_pixel_fast(az + az_rate * (stamp_s - t0), el)
        view = self.lut.view
        if px is not None and 0 <= px[0] <= view.width - 1 and 0 <= px[1] <= view.height - 1:
            self._move_to(px)
            self._maybe_transfer()  # near the edge: a view that holds the window

    def _move_to(self, px) -> None:
        """Carry the warp to view pixel px, its size and shape in angles kept: a view
        magnifies toward its edges (by 1.3 at 28 degrees off its axis), and a target
        coasted there is searched for at the size it has there."""
        m0, m1 = self._pixels_per_rad(self.b), self._pixels_per_rad(px)
        if m0 is not None and m1 is not None:
            self.A = m1 @ np.linalg.solve(m0, self.A)
        self.b = np.array(px, dtype=np.float64)

    def _pixels_per_rad(self, px) -> np.ndarray | None:
        """(2, 2): view pixels per radian across (azimuth, scaled by the cosine of the
        elevation) and up (elevation) at view pixel px; None at the view's horizon."""
        view = self.lut.view
        az, el = view.pixel_to_direction_fast(float(px[0]), float(px[1]))
        h = 1e-3
        across = view.direction_to_pixel_fast(az + h / max(math.cos(el), 1e-6), el)
        up = view.direction_to_pixel_fast(az, el + h)
        if across is None or up is None:
            return None
        p = np.asarray(px, dtype=np.float64)
        return np.column_stack([np.subtract(across, p), np.subtract(up, p)]) / h

    def _search(self, roi, origin, radius_px, scales, avoid=(), turns=(0.0,)):
        """Normalised correlation of the template over +-radius_px view pixels about b,
        at each of `scales` times the warp, turned by each of `turns` (rad, in the view);
        peaks where a look-alike should be (`avoid`: view pixels) ignored. Returns (rho,
        the warp of the best scale and turn, the peak's shift in its samples)."""
        nx, ny = self.n
        A_base = self.A
        best = (-1.0, A_base, np.zeros(2))
        for k, turn in itertools.product(scales, turns):
            self.A = turned(A_base, turn) * k
            s = self._scale()
            R = self._search_samples(s, radius_px)
            window = self._sample(roi, origin, nx + 2 * R, ny + 2 * R)
            score = cv2.matchTemplate(window, self.T_u8, cv2.TM_CCOEFF_NORMED)
            if avoid:
                inv = np.linalg.inv(self.A)
                yy, xx = np.ogrid[-R : R + 1, -R : R + 1]
                for px in avoid:
                    ox, oy = inv @ (px - self.b)
                    r = max(2.0, math.radians(LOOKALIKE_DEG) * self.lut.view.f / s)
                    score[((xx - ox) ** 2 + (yy - oy) ** 2) <= r * r] = -1.0
            _, rho, _, loc = cv2.minMaxLoc(score)
            if turn:  # a turned template must do clearly better (its rho is returned less it)
                rho -= TURN_MARGIN
            if rho > best[0]:
                dx, dy = loc[0] - R + peak(score, loc, 0), loc[1] - R + peak(score, loc, 1)
                shift = np.array([dx, dy])
                best = (rho, self.A, shift)
        self.A = A_base
        return best

    def _scan_lookalikes(self, image: np.ndarray, stamp_s: float) -> None:
        """Remember where, about the target, something else matches the template as well
        (a copy of the poster): after a loss, a re-lock there is no re-lock. Searched
        over the recovery search's widest reach and, beyond it, over the sectors the sweep
        while recovering reaches (RECOVERY_SWEEP_SECTORS: +-50 deg), as offsets of
        direction from the target."""
        p = self.params
        s = self._scale()
        R = self._search_samples(s, 2 * p.recovery_radius_px)
        raw, origin = self._roi(image, pad=R + 2)
        nx, ny = self.n
        window = self._sample(lowpass(raw, s), origin, nx + 2 * R, ny + 2 * R)
        score = cv2.matchTemplate(window, self.T_u8, cv2.TM_CCOEFF_NORMED)
        own = max(nx, ny) / 2  # the target's own peak and its shoulders
        yy, xx = np.ogrid[-R : R + 1, -R : R + 1]
        score[(xx * xx + yy * yy) <= own * own] = -1.0
        az0, el0 = self.lut.view.pixel_to_direction_fast(*self.b)
        found = []
        for _ in range(3):
            _, rho, _, loc = cv2.minMaxLoc(score)
            if rho < p.min_correlation - 0.1:
                break
            px = self.b + self.A @ np.array([loc[0] - R, loc[1] - R], dtype=np.float64)
            az, el = self.lut.view.pixel_to_direction_fast(*px)
            found.append((wrap_angle_rad(az - az0), el - el0, stamp_s))
            score[((xx - (loc[0] - R)) ** 2 + (yy - (loc[1] - R)) ** 2) <= own * own] = -1.0
        # the sectors beside the target's (its own is the local scan's), at the first
        # scan and then at most every SECTOR_SCAN_S (within LOOKALIKE_MEMORY_S, so what
        # they found stays remembered; a scan frame with them takes 6-8 ms): a sector's
        # best peak, one per sector (tables made about the target now, kept for the next
        # scan while it has moved less than SCAN_TABLES_KEEP_DEG)
        found_beside = []
        if stamp_s - self._sector_scan_s >= SECTOR_SCAN_S:
            self._sector_scan_s = stamp_s
            sectors = self._scan_sectors(az0, el0, s, stamp_s)
            found_beside = sectors.peaks(
                image, self.T_u8, RECOVERY_SWEEP_SECTORS, frames=1, with_start=False
            )
        for rho, sector, loc in found_beside:
            if rho < WIDE_MIN_CORRELATION:  # (what the sweep would align)
                continue
            az, el = (float(v) for v in ray_to_direction(_unit(sector.centre_ray(loc, self.n))))
            found.append((wrap_angle_rad(az - az0), el - el0, stamp_s))
        # one not found this time (hidden by a passer-by) is kept a while: forgetting it is
        # what would let a re-lock take it
        tol = math.radians(LOOKALIKE_DEG)
        kept = [
            old
            for old in self._lookalikes
            if stamp_s - old[2] <= LOOKALIKE_MEMORY_S
            and all(math.hypot(old[0] - f[0], old[1] - f[1]) > tol for f in found)
        ]
        self._lookalikes = found + kept

    def _scan_sectors(self, az0: float, el0: float, scale: float, stamp_s: float) -> WideSearch:
        """The look-alike scan's sector tables about (az0, el0) rad at this scale: those of
        the last scan while the target has moved less than SCAN_TABLES_KEEP_DEG and the
        scale less than 10 % (a sector's tables cost about 1 ms to make)."""
        old = self._scan_tables
        if old is not None:
            (a, e, sc), tables = old
            moved = math.hypot(wrap_angle_rad(az0 - a), el0 - e)
            near = moved < math.radians(SCAN_TABLES_KEEP_DEG)
            if near and abs(scale / sc - 1.0) < 0.1:
                return tables
        tables = self._new_sweep(az0, el0, scale, stamp_s)
        self._scan_tables = ((az0, el0, scale), tables)
        return tables

    def _lookalike_pixels(self) -> list[np.ndarray]:
        """View pixels where the remembered look-alikes should be now (about the
        prediction)."""
        if not self._lookalikes:
            return []
        az0, el0 = self.lut.view.pixel_to_direction_fast(*self.b)
        out = []
        for daz, d_el in self._lookalike_offsets():
            px = self.lut.view.direction_to_pixel_fast(az0 + daz, el0 + d_el)
            if px is not None:
                out.append(np.array(px, dtype=np.float64))
        return out

    def _is_lookalike(self, ray: np.ndarray) -> bool:
        az0, el0 = self.lut.view.pixel_to_direction_fast(*self.b)
        az, el = (float(v) for v in ray_to_direction(ray))
        return any(
            math.hypot(wrap_angle_rad(az - az0 - daz), el - el0 - d_el)
            <= math.radians(LOOKALIKE_DEG)
            for daz, d_el in self._lookalike_offsets()
        )

    def _lookalike_offsets(self) -> list[tuple[float, float]]:
        """The look-alikes' offsets now: an approach spreads them as it grows the target
        (both go as one over the range), at the growth rate of the last second tracked."""
        t, rate = self._now, self._growth_per_s()
        out = []
        for daz, d_el, seen in self._lookalikes:
            k = math.exp(max(-1.0, min(1.0, rate * (t - seen))))
            out.append((daz * k, d_el * k))
        return out

    def _clean_bar(self, stamp_s: float) -> float:
        """The residual a clean fix may have: CLEAN_RATIO x the median of the last
        second's clean residuals + CLEAN_MARGIN (inf without any). A baseline older than
        a second is forgotten, so that a lasting change of the image (noise, a blurred
        turn) is clean again after a second; a re-acquired target may look otherwise."""
        if self.status != TRACKING:
            self._residuals = []
        recent = self._residuals
        while recent and stamp_s - recent[0][0] > 1.0:
            recent.pop(0)
        if not recent:
            return math.inf
        bar = CLEAN_RATIO * statistics.median(r for _, r, _ in recent) + CLEAN_MARGIN
        measured = [v for _, _, v in recent if not math.isnan(v)]
        enough = len(measured) >= NOISE_MIN_FIXES
        self._bar_noise = max(statistics.median(measured), NOISE_MIN_SHARE) if enough else math.nan
        if len(recent) >= NOISE_MIN_FIXES:
            self._noise_ref = (bar, self._bar_noise, stamp_s)
        return bar

    def _noisy_match(self, rho: float, residual: float, bar: float) -> bool:
        """A match under rho_min that the image's noise explains. Clean fixes of residual
        r (the median of the last second's) cap a true match's correlation near 1 - r / 2
        (unit-variance patches: SSD = 2 - 2 rho); a match within the clean bar and within
        NOISE_RHO_MARGIN of that cap (NOISE_RELOCK_MARGIN while recovering; never under
        NOISE_MIN_CORRELATION) is the target in a noisy frame (noise turned up by a
        camera's gain lowers the search's peak, not the fit's place).

        Where the fitted box's noise share (noise.py: noise over signal) is higher than
        it was in those fixes (the median over NOISE_MIN_FIXES measured ones), r grows by
        the ratio, at most NOISE_MAX_LOUDER times, as a noise-dominated residual does: a
        gain rising faster than a second's fixes can follow. A box under NOISE_MIN_RATIO of
        their share is not noisy the same way, and nothing under rho_min is kept there.

        The noise is measured on NOISE_MIN_FIXES clean fixes or more; with fewer
        (recovering, or the frames that confirm a re-lock, whose own residual is kept as
        clean with no bar) it is the last so measured, for NOISE_MEMORY_S: a camera's noise
        outlasts a loss, and a re-lock in it must not wait for a peak that the noise keeps
        under rho_min."""
        noise = self._bar_noise
        if len(self._residuals) < NOISE_MIN_FIXES or not math.isfinite(bar):
            bar, noise, when = self._noise_ref
            if self._now - when > NOISE_MEMORY_S:
                return False
        if not math.isfinite(bar):
            return False
        louder = 1.0
        if not math.isnan(noise):
            share = self._noise_now()
            louder = 1.0 if math.isnan(share) else share / noise
        if louder < NOISE_MIN_RATIO:
            return False  # a box far quieter than the fixes': its poor match is not noise
        r = (bar - CLEAN_MARGIN) / CLEAN_RATIO * min(max(1.0, louder), NOISE_MAX_LOUDER)
        within_bar = residual <= CLEAN_RATIO * r + CLEAN_MARGIN
        # recovering, the search reaches further, and its best peak in the noise with it:
        # a tighter margin (the poster's other half beside a flat wall matched at 0.67
        # against a bound of 0.66, 13 deg off, under noise of 55)
        margin = NOISE_RHO_MARGIN if self.status == TRACKING else NOISE_RELOCK_MARGIN
        bound = max(1.0 - 0.5 * r - margin, NOISE_MIN_CORRELATION)
        return within_bar and rho >= bound

    def _noise_now(self) -> float:
        """The fitted box's noise share (noise.py) in this frame's camera image, measured
        once, when asked; NaN for a box under 3 x 3 camera pixels. The box's, not the
        search window's: what else the window holds (a flat wall beside the target) would
        be taken for noise; and in the camera image, not the view: a view's resampling
        smooths the noise by as much as its interpolation's phase, which a view transfer
        changes."""
        if self._frame_noise is None:
            x0, y0, x1, y1 = self._window_extent(0.0)
            view = self.lut.view
            j0, j1 = max(0, math.floor(x0)), min(view.width, math.ceil(x1) + 1)
            i0, i1 = max(0, math.floor(y0)), min(view.height, math.ceil(y1) + 1)
            self._frame_noise = math.nan
            if j1 - j0 >= 2 and i1 - i0 >= 2:
                u0, v0, u1, v1 = self._disc_rect((j0, i0, j1, i1))  # (the mirror's only)
                h, w = self._image.shape[:2]
                u0, v0, u1, v1 = max(0, u0), max(0, v0), min(w, u1), min(h, v1)
                if u1 - u0 >= 3 and v1 - v0 >= 3:
                    self._frame_noise = noise_share(self._image[v0:v1, u0:u1])
        return self._frame_noise

    def _is_clean(self, residual: float, stamp_s: float, bar: float) -> bool:
        """Whether this fix is clean (within bar, this frame's _clean_bar); a clean one's
        residual is kept."""
        if math.isfinite(bar):
            self._last_bar = bar
        if residual > bar:
            return False
        # (a fix this clean measures no noise worth having: the time is saved)
        noise = self._noise_now() if residual >= AVERAGE_MIN_RESIDUAL else math.nan
        self._residuals.append((stamp_s, residual, noise))
        return True

    def _note_size(self, stamp_s: float) -> None:
        """A clean fix, after this frame's re-cut or drift correction: the last clean fix
        (stamp, log size), and its size among the last second's for the growth rate."""
        g = self._log_size()
        self._clean = (stamp_s, g)
        self._sizes.append((stamp_s, g))
        while stamp_s - self._sizes[0][0] > 1.0:
            self._sizes.pop(0)

    def _log_size(self) -> float:
        """The log of the designated box's size in angles (rad; the geometric mean of its
        width and height): in angles, since a box in view pixels looks larger toward the
        view's edges, and a turn would pass for an approach."""
        w, h = self._box_angles()
        return math.log(max(w * h, 1e-12)) / 2

    def _aspect_change(self) -> float:
        """|log| of the designated box's aspect (in angles) against the first box's."""
        w, h = self._box_angles()
        return abs(math.log(max(w, 1e-9) / max(h, 1e-9)) - self._first_log_aspect)

    def _box_angles(self) -> tuple[float, float]:
        """The angles (rad) across and up the designated box, between its edges' middles."""
        view = self.lut.view
        cam = np.empty((4, 3))
        cam[:, :2] = _STATE_POINTS[5:] @ self.designated_corners()
        cam[:, 0] -= (view.width - 1) / 2.0
        cam[:, 1] -= (view.height - 1) / 2.0
        cam[:, 2] = view.f
        top, right, bottom, left = cam.tolist()  # angles are the same in any frame
        w = math.acos(max(-1.0, min(1.0, cosine(right, left))))
        h = math.acos(max(-1.0, min(1.0, cosine(top, bottom))))
        return w, h

    def _growth_per_s(self) -> float:
        """d log(size) / dt over the last second's clean fixes (what an approach does to
        the target while it is hidden); 0 without enough of them. Fitted only when asked."""
        sizes = self._sizes
        if len(sizes) < 5 or sizes[-1][0] - sizes[0][0] < 0.3:
            return 0.0
        n = len(sizes)
        mt = sum(t for t, _ in sizes) / n
        mg = sum(g for _, g in sizes) / n
        den = sum((t - mt) ** 2 for t, _ in sizes)
        return sum((t - mt) * (g - mg) for t, g in sizes) / den if den > 0 else 0.0

    def _refine(self, roi: np.ndarray, origin: np.ndarray) -> float:
        if self.params.aligner == "ecc":
            return self._refine_ecc(roi, origin)
        nx, ny = self.n
        for _ in range(self.params.affine_iterations):
            w = self._sample(roi, origin, nx, ny)
            mean, std = cv2.meanStdDev(w)
            sd = float(std[0, 0])
            if sd < 1e-6:
                return math.inf
            dp = (self.step @ w.reshape(-1) - float(mean[0, 0]) * self._step_sum) / sd
            dp -= self._step_T
            self.A, self.b = compose_inverse(self.A, self.b, dp)
            if abs(dp[4]) < 1e-3 and abs(dp[5]) < 1e-3:
                break
        e = self._error(roi, origin, nx, ny)
        return math.inf if e is None else mean_square(e)

    def _refine_weighted(
        self,
        roi: np.ndarray,
        origin: np.ndarray,
        trust_roi: np.ndarray | None,
        keep: np.ndarray | None = None,
        own_level: bool = False,
    ) -> tuple[float, float]:
        """The Gauss-Newton alignment with each sample weighted by how much of it is the
        camera's (bloom suppression's inventions weigh nothing): the residual and the
        normalised correlation over the trusted samples. With less than MIN_TRUSTED of
        the template trusted, the patch cannot vouch for itself: inf, 0. own_level: the
        template too normalised over the weighted samples, as the patch is (the seen side
        of a dark target half behind a bright pole is no unit-variance part of the
        whole), not over all of them."""
        nx, ny = self.n
        sd = self._sd
        T = self.T.reshape(-1)
        moved = math.inf  # samples the warp has moved since the weights were taken
        for _ in range(self.params.affine_iterations):
            # the weights (and the Hessian) again once the warp has moved, where they
            # depend on it (bloom's invented pixels are where they are in the view)
            if moved > 0.5 and (trust_roi is not None or math.isinf(moved)):
                wt = self._weights(trust_roi, origin, keep)  # (0 or 1: a mask)
                if wt.sum() < MIN_TRUSTED * wt.size:
                    return math.inf, 0.0
                mask = wt.reshape(ny, nx).view(np.uint8)
                sd_wt = sd * wt[:, None]
                try:  # a narrow trusted strip may not constrain every parameter
                    H_inv = np.linalg.inv(sd.T @ sd_wt)
                except np.linalg.LinAlgError:
                    return math.inf, 0.0
                T_wt, spread = T, 1.0
                if own_level:
                    # its gradients are the whole template's over its spread there,
                    # which scales the step by it
                    level, dev = cv2.meanStdDev(self.T, mask=mask)
                    spread = max(float(dev[0, 0]), 1e-6)
                    T_wt = (T - float(level[0, 0])) / spread
                # H^-1 SD^T e for the normalised error e = (w - mean) / std - T, as in
                # _refine: (step @ w - mean * step_sum) / std - step_T, no error image
                step = H_inv @ sd_wt.T
                step_sum, step_T = step.sum(axis=1), step @ T_wt
                moved = 0.0
            w = self._sample(roi, origin, nx, ny)
            mean, std = cv2.meanStdDev(w, mask=mask)
            sd_w = float(std[0, 0])
            if sd_w < 1e-6:
                return math.inf, 0.0
            dp = (step @ w.reshape(-1) - float(mean[0, 0]) * step_sum) / sd_w - step_T
            dp *= spread
            self.A, self.b = compose_inverse(self.A, self.b, dp)
            moved += math.hypot(dp[4], dp[5])
            if abs(dp[4]) < 1e-3 and abs(dp[5]) < 1e-3:
                break
        wt = self._weights(trust_roi, origin, keep)
        w = self._sample(roi, origin, nx, ny).reshape(-1).astype(np.float64)[wt]
        T = self.T.reshape(-1).astype(np.float64)[wt]
        w_sd = w.std() if len(w) >= MIN_TRUSTED * wt.size else 0.0
        if w_sd < 1e-6:
            return math.inf, 0.0
        e = (w - w.mean()) / w_sd
        Tn = (T - T.mean()) / max(T.std(), 1e-6)
        return float(np.mean((e - Tn) ** 2)), float(np.mean(e * Tn))

    def _half_peaks(
        self, roi, origin, A, b, radius_px, avoid
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Where the template's left and right halves each correlate best (at least
        HALF_MIN_CORRELATION), over the search's reach about b: the warps (A, b') that put
        the whole template there; none within LOOKALIKE_DEG of a look-alike (`avoid`)."""
        nx, ny = self.n
        r_avoid = math.radians(LOOKALIKE_DEG) * self.lut.view.f
        saved = self.A, self.b
        self.A, self.b = A, b
        R = self._search_samples(self._scale(), radius_px)
        window = self._sample(roi, origin, nx + 2 * R, ny + 2 * R)
        self.A, self.b = saved
        h = nx // 2
        out = []
        for part, left_col in ((self.T_u8[:, :h], 0), (self.T_u8[:, h:], h)):
            # within the search's reach: the whole template's shift in [-R, R]
            score = cv2.matchTemplate(window, part, cv2.TM_CCOEFF_NORMED)
            score = score[:, left_col : left_col + 2 * R + 1]
            _, rho, _, loc = cv2.minMaxLoc(score)
            if rho >= HALF_MIN_CORRELATION:
                shift = np.array([loc[0] - R, loc[1] - R], dtype=np.float64)
                start = b + A @ shift
                if all(np.hypot(*(start - px)) > r_avoid for px in avoid):
                    out.append((A, start))  # not where a look-alike should be
        return out

    def _around_occluder(
        self, roi, origin, trust_roi, band_now=None
    ) -> tuple[float, float, bool] | None:
        """The alignment again without the template samples an occluder's band covers:
        (residual, correlation) over the rest, and whether the band covered the designated
        centre at either aligned warp; None when no such band stands out or it is too
        wide. band_now: what _occluder gives at the warp now, when the caller has it."""
        residual = rho = math.inf
        hidden = False  # whether the band reached the centre after either alignment
        left_out = None  # the band the last alignment left out
        for k in range(3):  # the band where the alignment starts, where it ends, and at last
            found = band_now if k == 0 and band_now is not None else None
            bad, over_centre, share = found or self._occluder(roi, origin)
            # over the centre at either aligned warp: an occluder leaving the centre
            # shows less of itself once the fit has moved toward the rest (a claim one
            # frame too early, while the centre was still hidden)
            hidden = hidden or (k > 0 and over_centre)
            if k == 2 and (bad is None or share <= MAX_OCCLUDED):
                return residual, rho, hidden  # (nothing may stand across the final warp)
            if bad is None or share > MAX_OCCLUDED:
                return None
            if left_out is not None and np.array_equal(bad, left_out):
                # the same band where the alignment ended: aligning again without it
                # would start where it stands, and end there
                return residual, rho, hidden
            residual, rho = self._refine_weighted(roi, origin, trust_roi, ~bad)
            left_out = bad
            if not math.isfinite(residual):
                return None
        return None

    def _fit_seen_part(
        self, roi, origin, aligned: bool = False
    ) -> tuple[float, float, float] | None:
        """A re-lock's fit to the part of a target an occluder leaves seen, from the warp
        now (`aligned`: the whole template's fit already): (residual, correlation) over
        the part, and the whole template's residual at that warp (the next frame's whole
        fit rises from it, not from the part's).

        _around_occluder finds the band in the whole template's error, normalised over
        every sample: a pole over a third of a dark poster inflates the spread, the
        poster's side then errs nearly as much as the pole's, and only the pole's core
        stands out. Here the band found is left out, the fit runs again over the rest
        (the template, too, normalised over it), and the band is looked for again in the
        error normalised over the rest, where more of the pole stands out, until it no
        longer changes. None when nothing stands out at first (the whole template's fit
        is the one: a very bright occluder over a dark target gets none either), when
        the last fit's band or the band found at it covers the designated centre (the
        bands found at the fits before, over parts still wrong, may come and go), when
        more than MAX_OCCLUDED of the columns or the samples would be left out, or when
        the band still moves after SEEN_PART_FITS fits."""
        nx, ny = self.n
        i, j = self._centre_sample()
        if not (0 <= j < nx and 0 <= i < ny) or self._T_trust is not None:
            return None  # (a template partly invented over a bloom: no such claim)
        T = self.T.reshape(-1).astype(np.float64)
        keep = np.ones(nx * ny, bool)
        tried = [keep]
        for k in range(SEEN_PART_FITS):
            fit_keep = keep
            if k > 0 or not aligned:  # (the first fit's residual is never returned)
                residual, rho = self._refine_weighted(roi, origin, None, keep, own_level=True)
                if not math.isfinite(residual):
                    return None
            w = self._sample(roi, origin, nx, ny).reshape(-1).astype(np.float64)
            found = occluder_mask(_error_over(w, T, keep).reshape(ny, nx))
            if found is None:
                if k == 0:
                    return None
                break
            covered, share = found
            band = covered.reshape(-1)
            if share > MAX_OCCLUDED or band.mean() > MAX_OCCLUDED:
                return None
            keep = ~band
            if any(np.array_equal(keep, m) for m in tried):
                break  # (the band where a fit left it out, or edges that come and go)
            tried.append(keep)
        else:
            return None
        if not (keep[i * nx + j] and fit_keep[i * nx + j]):
            return None  # (in a cycle, either band over the centre hides it)
        e = self._error(roi, origin, nx, ny)
        return residual, rho, math.inf if e is None else mean_square(e)

    def _centre_point(self) -> tuple[float, float]:
        """(column, row) of the designated centre in template samples, continuous (the box
        in template samples is D @ box_first); it may lie outside the template's grid."""
        nx, ny = self.n
        centre = self.D @ self._box_first.mean(axis=0)
        return float(centre[0]) + (nx - 1) / 2, float(centre[1]) + (ny - 1) / 2

    def _centre_sample(self) -> tuple[int, int]:
        """(row, column) of the template sample nearest the designated centre."""
        x, y = self._centre_point()
        return int(round(y)), int(round(x))

    def _occluder(self, roi, origin) -> tuple[np.ndarray | None, bool, float]:
        """(nx * ny,) bool, row-major: the template samples an occluder's band covers at
        the warp now (an upright band's columns, or a lying one's rows, with the band's
        edges), or None when none stands out; whether the band covers the designated
        centre; the share of the columns (rows) the band itself covers."""
        nx, ny = self.n
        e = self._error(roi, origin, nx, ny)
        found = None if e is None else find_occluder(e)
        if found is None:
            return None, False, 0.0
        x, y = self._centre_point()
        # hidden when the band reaches the centre point: the centre goes behind the
        # occluder before the band's core reaches it, hence the margin (OccluderBand)
        inside = -0.5 <= x < nx - 0.5 and -0.5 <= y < ny - 0.5
        hidden = not inside or found.reaches(x, y)
        return found.covered.reshape(-1), hidden, found.share

    def _weights(
        self, trust_roi: np.ndarray | None, origin: np.ndarray, keep: np.ndarray | None = None
    ) -> np.ndarray:
        """(n,) bool: the samples that are the camera's, in the image and in the template
        (and in `keep`, when given)."""
        nx, ny = self.n
        wt = np.ones(nx * ny, bool) if keep is None else keep.copy()
        if trust_roi is not None:
            wt &= sample_affine(trust_roi, origin, self.A, self.b, nx, ny).reshape(-1) > 0.5
        if self._T_trust is not None:
            wt &= self._T_trust
        return wt

    def _recut_clean(self, raw: np.ndarray, origin: np.ndarray, stamp_s: float) -> None:
        """The bloom that hid part of the template has gone: cut it again, whole, where it
        is now (a re-cut at the current warp, its size unchanged)."""
        self._cut_template(lowpass(raw, self._scale()), origin)
        self.recuts += 1
        self.size_history.append(SizeEvent(stamp_s, *self._designated_size(), "sample"))

    def _refine_ecc(self, roi: np.ndarray, origin: np.ndarray) -> float:
        """The peer aligner: OpenCV's ECC (affine), same iterations, same residual."""
        nx, ny = self.n
        pad = 4
        window = self._sample(roi, origin, nx + 2 * pad, ny + 2 * pad)
        warp = np.array([[1.0, 0.0, pad], [0.0, 1.0, pad]], np.float32)  # template -> window
        crit = (
            cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
            self.params.affine_iterations,
            1e-4,
        )
        try:
            _, warp = cv2.findTransformECC(
                self.T_u8, window, warp, cv2.MOTION_AFFINE, crit, None, 1
            )
        except cv2.error:
            return math.inf
        # window sample (i, j) -> view: b + A ((i, j) - centre of the window grid)
        L = warp[:, :2].astype(np.float64)
        t = warp[:, 2].astype(np.float64) + L @ np.array([(nx - 1) / 2, (ny - 1) / 2])
        t -= np.array([(nx - 1) / 2 + pad, (ny - 1) / 2 + pad])
        self.A, self.b = self.A @ L, self.b + self.A @ t
        e = self._error(roi, origin, nx, ny)
        return math.inf if e is None else mean_square(e)

    def _error(self, roi, origin, nx, ny) -> np.ndarray | None:
        """Variance-normalised warped image minus template; None if the patch is flat."""
        return normalised_error(self._sample(roi, origin, nx, ny), self.T)

    def _sane(self, residual: float, A_from: np.ndarray, *more: np.ndarray) -> bool:
        """The warp is a view of a target: not mirrored, its centre in the view, and not
        reshaped by the alignment beyond what one frame does from any of A_from (where
        the alignment started, what was predicted: a search's turned hypothesis turned
        back is no reshaping) unless it fits nearly perfectly: a collapsing warp fits
        anything a little (a view transfer's linearised warp is corrected, and fits)."""
        (a, b), (c, d) = self.A.tolist()
        det = a * d - b * c
        if not det > 0 or not math.isfinite(det):
            return False
        if self._aspect_change() > math.log(MAX_ASPECT):
            return False  # a box collapsed (onto a pole's edge, say)
        step = min(shape_step(A, self.A) for A in (A_from, *more))
        if step > MAX_SHAPE_STEP and residual > BIG_STEP_MAX_RESIDUAL:
            return False
        x, y = self.b.tolist()
        return 0 <= x <= self.lut.view.width - 1 and 0 <= y <= self.lut.view.height - 1

    # ------------------------------------------------------ template updates
    def _designated_size(self) -> tuple[float, float]:
        return box_size(self.designated_corners())

    def _maybe_recut(
        self,
        raw: np.ndarray,
        roi: np.ndarray,
        origin: np.ndarray,
        stamp_s: float,
        image: np.ndarray,
        residual: float,
    ) -> str:
        """Re-cut at the reference size, same centre, when size or shape drifted too far:
        from `raw` (view pixels from origin), unless an occluder's band stands across the
        patch in `roi` (raw low-passed at the warp's scale) or its shape is far from the
        first box's (either would be cut into the template, and followed from then on).
        CUT, NO_CUT (none due, or the cut had too little texture) or REFUSED; REFUSED
        too when the patch (fitted at `residual`) has something across it that the
        first template sees (see _first_sees_occluder)."""
        p = self.params
        sx, sy = self._axis_scales()
        rx, ry = sx / self.cut_size[0] - 1.0, sy / self.cut_size[1] - 1.0
        dw, dh = self._designated_size()  # SAmax: against the first template
        total = max(dw / self.first_size[0], dh / self.first_size[1])
        event = None
        if max(rx, ry) > p.max_growth or total > p.max_total_growth:
            event = "grew"
        elif min(rx, ry) < -p.max_growth:
            event = "shrank"
        else:
            rot, ax, ay, skew = affine_shape(self.A)
            if (
                abs(rot) > math.radians(p.max_rotation_deg)
                or abs(skew) > p.max_skew
                or abs(ax / ay - 1.0) > p.max_aspect_change
            ):
                event = "shape"
            elif self.lut.view != self._cut_view and self._cut_off_axis > math.radians(
                RECUT_OFF_AXIS_DEG
            ):
                # in another view than the template's: a template cut far off its view's
                # axis is magnified unevenly across (1/cos^2), which no affine warp undoes
                event = "view"
        if event is None:
            return NO_CUT
        if self._aspect_change() > math.log(RECUT_MAX_ASPECT):
            return REFUSED
        if self._occluder(roi, origin)[0] is not None:
            return REFUSED
        if self._first_sees_occluder(image, residual):
            return REFUSED
        A_old = self.A
        self.A = np.eye(2) * self.ref_scale
        try:
            self._cut_template(lowpass(raw, self.ref_scale), origin)
        except TrackingError:
            self.A = A_old  # keep the old template rather than a blank one
            self.cut_size = (sx, sy)
            return NO_CUT
        # carry the designated box with the recent trend of the warp, not this frame's
        # estimate alone: a re-cut fires when the estimate first crosses the threshold,
        # which favours frames whose noise points up, and the bias would add up cut by cut
        self.D = np.linalg.inv(self.A) @ self._smoothed(A_old, stamp_s) @ self.D
        self._a_hist = []
        self.recuts += 1
        self._correct_drift(image)
        self.size_history.append(SizeEvent(stamp_s, *self._designated_size(), event))
        return CUT

    def _first_sees_occluder(self, image: np.ndarray, residual: float) -> bool:
        """Whether a patch fitted at `residual` (FIRST_CHECK_RESIDUAL to
        RESHAPE_MAX_RESIDUAL) has something across it that the first template sees: at
        the tracked warp over the whole designated box, an occluder's band over
        FIRST_BAND_SHARE of it (of its part in the view) or more; not when under
        DRIFT_MIN_SEEN of it is in the view. Then nothing of the patch goes into the
        template, neither re-cut nor averaged: a template updated frame by frame takes in
        a walker a little at a time (in a blurred weave, whose residuals keep every fix
        clean), and then follows it. Looked at only where the patch would go in (a render
        of the whole box)."""
        if not FIRST_CHECK_RESIDUAL <= residual <= RESHAPE_MAX_RESIDUAL:
            return False  # (over it no re-cut is made, and the averaging is as it was)
        footprint = self._first_footprint(image)
        if footprint is None:
            return False
        roi, origin, aff, seen = footprint
        share = self._first.occluded_share(roi, origin, aff, self.P, self.n, seen)
        return share >= FIRST_BAND_SHARE

    def _first_footprint(self, image: np.ndarray):
        """Where the first template is at the tracked warp: the view's pixels about the
        whole designated box (from the debloomed camera image, low-passed at the first
        template's sampling there) and their origin, the affine warp (3 x 3) the first
        template's homography P follows, and the samples in the view ((nx * ny,) bool,
        row-major; None when all are). None when under DRIFT_MIN_SEEN of them are: a box
        reaching out of the view (a target that fills it, close by) is taken over the
        samples the view holds when they are most of the box."""
        AD = self.A @ self.D
        aff = np.eye(3)
        aff[:2, :2], aff[:2, 2] = AD, self.b
        hx, hy = self.half
        pad = 1 + 4 / max(hx, hy)  # about 4 samples
        H = self._first.to_view(aff, self.P)
        c = apply_homography(H, centred_corners(hx * pad, hy * pad))
        view = self.lut.view
        x0, y0 = (int(math.floor(v)) - 1 for v in c.min(axis=0))
        x1, y1 = (int(math.ceil(v)) + 2 for v in c.max(axis=0))
        seen = None
        if x0 < 0 or y0 < 0 or x1 > view.width or y1 > view.height:
            xs, ys = self._grid()
            at = apply_homography(H, np.column_stack([xs.reshape(-1), ys.reshape(-1)]))
            seen = view.contains(at)
            if seen.mean() < DRIFT_MIN_SEEN:
                return None
            seen = None if seen.all() else seen  # (only the padding reached out)
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, view.width), min(y1, view.height)
        rect = (x0, y0, x1, y1)
        raw, origin = self._roi_rect(self._debloomed(image, None, rect), rect)
        return lowpass(raw, math.sqrt(abs(np.linalg.det(AD)))), origin, aff, seen

    def _correct_drift(self, image: np.ndarray) -> None:
        """Align the first template over the whole designated box, from where the re-cuts
        carried it, and keep the corrected shape when the first template still matches
        (the drift correction of Matthews, Ishikawa & Baker's template update): each
        re-cut carries the box on one estimate, and their small errors of scale add up
        at the corners of a box that has grown far beyond the template. The correction
        is a homography of the first template's coordinates (P), so that a box seen
        obliquely, no longer a parallelogram, is followed too. Only on a grown box (the
        image then holds the first template's detail), over the part of it in the view
        when that is most of it."""
        p = self.params
        scale = math.sqrt(abs(np.linalg.det(self.A @ self.D)))
        if not p.correct_drift or scale < self.ref_scale * (1.0 + p.max_growth):
            return
        footprint = self._first_footprint(image)
        if footprint is None:
            return
        roi, origin, aff, seen = footprint
        first = self._first
        P = first.align(
            roi, origin, aff, self.P, self.n, p.affine_iterations, RESHAPE_MAX_RESIDUAL, seen
        )
        if P is None:
            return
        hx, hy = self.half
        after = apply_homography(first.to_view(aff, P), centred_corners(hx, hy))
        if not modest(self.designated_corners(), after):
            return
        self._set_P(P)
        self.drift_corrections += 1

    def _smoothed(self, A_now: np.ndarray, stamp_s: float) -> np.ndarray:
        """The warp's linear part at stamp_s from a line fitted to the recent frames."""
        hist = self._a_hist[-12:]
        if len(hist) < 5:
            return A_now
        t = np.array([h[0] for h in hist]) - stamp_s
        M = np.array([h[1].reshape(-1) for h in hist])
        coef = np.polyfit(t, M, 1)  # (2, 4): slope, intercept per element
        return coef[1].reshape(2, 2)

    # --------------------------------------------------------------- windows
    def _window_corners(self, pad: float) -> np.ndarray:
        return centred_corners(*(self.half + pad)) @ self.A.T + self.b

    def _window_extent(self, pad: float) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1): the bounds of _window_corners(pad), without making them
        (the warped window is a parallelogram about b)."""
        (a, b), (c, d) = self.A.tolist()
        hx, hy = float(self.half[0]) + pad, float(self.half[1]) + pad
        ex, ey = abs(a) * hx + abs(b) * hy, abs(c) * hx + abs(d) * hy
        x, y = self.b.tolist()
        return x - ex, y - ey, x + ex, y + ey

    def _axis_scales(self) -> tuple[float, float]:
        """View pixels per template sample along the template's x and y axes."""
        (a, b), (c, d) = self.A.tolist()
        return math.hypot(a, c), math.hypot(b, d)

    def _scale(self) -> float:
        """View pixels per template sample: the square root of the warp's area change."""
        (a, b), (c, d) = self.A.tolist()
        return math.sqrt(abs(a * d - b * c))

    def designated_corners(self) -> np.ndarray:
        """(4, 2) view pixels of the box the operator designated, carried through re-cuts."""
        return self._box_first @ (self.A @ self.D).T + self.b

    def _set_P(self, P: np.ndarray) -> None:
        """The projective part of the designated box, and the box's corners through it in
        first-template samples (made once per correction, not per cycle)."""
        s0 = self._first.s0
        self.P = P
        self._box_first = apply_homography(
            np.diag([s0, s0, 1.0]) @ P @ np.diag([1 / s0, 1 / s0, 1.0]),
            centred_corners(*self.half),
        )

    def _search_samples(self, scale: float, radius_px: float | None = None) -> int:
        """A search radius set in view pixels, in template samples."""
        r = self.params.search_radius_px if radius_px is None else radius_px
        # at most MAX_SEARCH_SAMPLES: a warp shrunk far below a view pixel a sample would
        # make the search's window, and its time, grow without bound
        return max(2, min(MAX_SEARCH_SAMPLES, math.ceil(r / max(scale, 1e-6))))

    def _window_box(self) -> tuple[float, float, float, float]:
        return self._window_extent(self._search_samples(self._scale()))

    def _window_rect(self, pad: float) -> tuple[int, int, int, int]:
        """Integer view rectangle (x0, y0, x1, y1) holding the template + pad samples."""
        cx0, cy0, cx1, cy1 = self._window_extent(pad + 1)
        view = self.lut.view
        x0 = int(max(0, math.floor(cx0)))
        y0 = int(max(0, math.floor(cy0)))
        x1 = int(min(view.width, math.ceil(cx1) + 1))
        y1 = int(min(view.height, math.ceil(cy1) + 1))
        if x1 - x0 < 2 or y1 - y0 < 2:
            return 0, 0, view.width, view.height
        return x0, y0, x1, y1

    def _turned_window_rect(self, pad: float, turns) -> tuple[int, int, int, int]:
        """The view rectangle holding the template + pad samples turned by each of turns
        (rad): a turned search samples the corners of a window the unturned one misses."""
        A = self.A
        rects = []
        for turn in turns:
            self.A = turned(A, turn)
            rects.append(self._window_rect(pad))
        self.A = A
        x0s, y0s, x1s, y1s = zip(*rects, strict=True)
        return min(x0s), min(y0s), max(x1s), max(y1s)

    def _disc_rect(self, rect) -> tuple[int, int, int, int]:
        """The camera-image rectangle (u0, v0, u1, v1) that a view rectangle reads."""
        x0, y0, x1, y1 = rect
        mx = self.lut.map_x[y0:y1, x0:x1]
        my = self.lut.map_y[y0:y1, x0:x1]
        lo_x, hi_x, _, _ = cv2.minMaxLoc(mx)
        if lo_x < -1e3:  # part of the window lies outside the mirror
            valid = mx > -1e3
            if not valid.any():
                return 0, 0, 0, 0
            lo_x, hi_x = float(mx[valid].min()), float(mx[valid].max())
            my = my[valid]
        lo_y, hi_y, _, _ = cv2.minMaxLoc(my)
        return (int(lo_x) - 1, int(lo_y) - 1, int(hi_x) + 2, int(hi_y) + 2)

    def _debloomed(self, image, bands, rect):
        """The image with bloomed columns suppressed where the window reads (or itself);
        self._filled: where the suppression invented pixels (u0, u1, v0, v1 blocks)."""
        self._filled = []
        centre = getattr(self.camera, "radial_centre_px", None)
        if not self.params.suppress_blooming or centre is None:
            return image
        u0, v0, u1, v1 = self._disc_rect(rect)
        if bands is None:  # the columns this window reads, and a glow's reach about them
            reach = GLOW_REACH_PX + 1
            u0c, u1c = max(0, u0 - reach), min(image.shape[1], u1 + reach)
            bands = [b.shifted(u0c) for b in find_bloomed_columns(image[:, u0c:u1c])]
        bands = [b for b in bands if _reach(b)[1] > u0 and _reach(b)[0] < u1]
        if not bands:
            return image
        return suppress_blooming(image, *centre, (v0, v1), bands, self._filled)

    def _trust(self, rect) -> np.ndarray | None:
        """(H, W) float32 of the window's view pixels: 1 where the image is the camera's,
        0 where bloom suppression invented it; None when nothing was invented."""
        if not self._filled:
            return None
        mask = np.zeros(self._image_shape, np.uint8)
        for u0, u1, v0, v1 in self._filled:
            mask[v0:v1, max(0, u0 - 1) : u1 + 1] = 255  # with the interpolation's edges
        x0, y0, x1, y1 = rect
        m = self.lut.render_roi(mask, x0, y0, x1 - x0, y1 - y0).astype(np.float32)
        return 1.0 - m / 255.0

    def _roi(self, image: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray]:
        """The view's pixels around the warped template (+pad samples), as float32."""
        return self._roi_rect(image, self._window_rect(pad))

    def _roi_rect(self, image: np.ndarray, rect) -> tuple[np.ndarray, np.ndarray]:
        x0, y0, x1, y1 = rect
        roi = self.lut.render_roi(image, x0, y0, x1 - x0, y1 - y0)
        return roi.astype(np.float32), np.array([x0, y0], dtype=np.float64)

    def _sample(self, roi: np.ndarray, origin: np.ndarray, nx: int, ny: int) -> np.ndarray:
        """roi sampled on an nx x ny grid of template coordinates centred on the warp."""
        return sample_affine(roi, origin, self.A, self.b, nx, ny)

    # ---------------------------------------------------------- view transfer
    def _maybe_transfer(self) -> None:
        """Move the track to the bank view nearest the target when its window nears the
        view's edge, or when the template reaches far off the view's axis: a pinhole view
        magnifies toward its edges (by 1/cos^2 across), so a large template there is bent
        beyond what an affine warp follows."""
        view = self.lut.view
        m = self.params.edge_margin_px
        x0, y0, x1, y1 = self._window_box()
        near_edge = not (
            x0 >= m and y0 >= m and x1 <= view.width - 1 - m and y1 <= view.height - 1 - m
        )
        off_axis = _off_axis_rad(self._window_extent(0.0), view)
        if not near_edge and off_axis <= math.radians(MAX_OFF_AXIS_DEG):
            return
        ray = view.pixel_to_ray(self.b)
        if self.bank is not None:
            new = self.bank.nearest(ray)
        else:
            az, el = ray_to_direction(ray)
            new = ViewLUT.build(
                self.camera, VirtualView(float(az), float(el), view.width, view.height, view.f)
            )
        if new.view == view:
            return
        # only move when the new view holds the window better (no ping-pong)
        if near_edge:
            if clearance(self._window_box(), view) >= clearance(
                self._window_box_in(new.view), new.view
            ):
                return
        else:
            nearer = _off_axis_rad(self._window_box_in(new.view, 0.0), new.view)
            if nearer > off_axis - math.radians(OFF_AXIS_MARGIN_DEG):
                return
        self.transfer_to(new)

    def _window_box_in(
        self, view: VirtualView, pad: float | None = None
    ) -> tuple[float, float, float, float]:
        """The bounds of the window (pad samples about the template; the search's reach
        by default) seen in another view."""
        H = view_transfer_homography(self.lut.view, view)
        pad = self._search_samples(self._scale()) if pad is None else pad
        c = apply_homography(H, self._window_corners(pad))
        return (
            float(c[:, 0].min()),
            float(c[:, 1].min()),
            float(c[:, 0].max()),
            float(c[:, 1].max()),
        )

    def transfer_to(self, lut: ViewLUT) -> None:
        """Move the track into another view: W' = H o W, linearised at the template centre."""
        H = view_transfer_homography(self.lut.view, lut.view)
        c = self.b
        h = H @ np.array([c[0], c[1], 1.0])
        J = (H[:2, :2] * h[2] - np.outer(h[:2], H[2, :2])) / (h[2] * h[2])
        self.A = J @ self.A
        self._a_hist = [(t, J @ A) for t, A in self._a_hist]
        self.b = apply_homography(H, c)
        self.lut = lut
        self.transfers += 1

    # ------------------------------------------------------------ wide search
    def _wide_search(self, image, stamp_s, bands, t0) -> TrackState:
        """Search every 20 deg sector of azimuth for the template (vehicle stopped)."""
        p = self.params
        if self._wide is None:
            self._wide = self._new_wide_search(stamp_s)
        since_s = self._wide.since_s
        if self._sweep(image, stamp_s, bands):
            status = TRACKING
        else:
            status = LOST if stamp_s - since_s > p.wide_search_for_s else WIDE_SEARCH
        self.status = status
        self.state = self._state(
            status,
            stamp_s,
            self._sweep_residual,
            self._sweep_rho,
            time.perf_counter() - t0,
            self._window_box(),
        )
        return self.state

    def _off_sweep_start(self) -> float:
        """How far (rad) the prediction is from the sector the sweep started in."""
        start = self._wide.sectors[0].view
        az, el = self.lut.view.pixel_to_direction_fast(*self.b)
        return math.hypot(
            wrap_angle_rad(float(az) - start.azimuth_rad), float(el) - start.altitude_rad
        )

    def _sweep(self, image, stamp_s: float, bands) -> bool:
        """This frame's part of the sweep all around (wide_search.py): whether it re-locked
        (then tracking, the sweep done). Its best peak is kept as _sweep_rho."""
        p = self.params
        if self._wide is None:
            self._wide = self._new_wide_search(stamp_s)
        w = self._wide
        if bands is None and p.suppress_blooming:
            bands = find_bloomed_columns(image)
        centre = getattr(self.camera, "radial_centre_px", None)
        if bands and centre is not None:
            image = suppress_blooming(image, *centre, None, bands)
        # recovering, the vehicle on its way: only as far as the look-alike scan reaches,
        # over two frames, and not the start's sector, which the recovery's own search
        # about the prediction (+-64 px, +-20 deg) covers
        if self.status == RECOVERING:
            near = (RECOVERY_SWEEP_SECTORS, RECOVERY_SWEEP_FRAMES, False)
        else:
            near = (None, SWEEP_FRAMES, True)
        rho, sector, ray = self._wide_candidate(w.peaks(image, self.T_u8, *near))
        self._sweep_rho, self._sweep_residual = float(rho), math.inf
        w.hot = sector  # (until it fits: below; no peak worth aligning: none)
        if sector is None:
            return False
        s, view = sector.scale, sector.view
        lut = (
            self.bank.nearest(ray)
            if self.bank is not None
            else ViewLUT.build(
                self.camera,
                VirtualView(*map(float, ray_to_direction(ray)), view.width, view.height, view.f),
            )
        )
        saved = (self.A, self.b, self.lut)
        # the template's own sampling (no re-cut here: the designated box D is kept), and
        # the window for the largest start
        self.A = np.eye(2) * (s * max(SWEEP_SCALES))
        self.lut = lut
        self.b = start = lut.view.ray_to_pixel(ray)
        # a correlation peak is not enough: refine and pass the normal acceptance test
        R = self._search_samples(s)
        raw, origin = self._roi(self._debloomed(image, bands, self._window_rect(R + 2)), pad=R + 2)
        roi = lowpass(raw, s)
        # a peak under rho_min (the target turned or grown since, at the sweep's coarse
        # warp) must fit as well as a recovery's aligned re-lock; and, as there, a match
        # with an occluder's band over the designated centre is not claimed
        bar = p.max_residual
        if rho < p.min_correlation or self.status == RECOVERING:
            # (recovering, the vehicle goes on: no laxer than the recovery's own re-lock)
            bar = min(p.max_residual, max(REACQUIRE_MAX_RESIDUAL, self._loss_bar))
        if rho < p.min_correlation:
            # ... whose aligned correlation (SSD = 2 - 2 rho) must reach rho_min, as there
            bar = min(bar, 2.0 * (1.0 - p.min_correlation))
        fits, aligned = [], []
        for k in SWEEP_SCALES:
            A_k = np.eye(2) * (s * k)
            self.A, self.b = A_k, start
            r = self._refine(roi, origin)
            aligned.append((A_k, self.A, self.b))
            if self._sane(r, A_k):
                fits.append((r, self.A, self.b))
        part_fix = False
        if fits:
            residual, self.A, self.b = min(fits, key=lambda f: f[0])
            rise_from = residual
        if not fits or (
            residual > bar or (residual > CENTRE_CHECK_RESIDUAL and self._occluder(roi, origin)[1])
        ):
            # the target may be coming out from behind what hid it (which pulls the whole
            # template's fit its way, or off): the part of it seen must fit as an occluded
            # fix must while tracking; from the peak and from each half's (an occluder
            # over one half pulls the whole template's peak off the target), at each size
            self.A, self.b = np.eye(2) * s, start
            avoid = self._lookalike_pixels()
            halves = self._half_peaks(roi, origin, self.A, start, p.search_radius_px, avoid)
            # (the whole fits from the peak are the first alignments of those from it; a
            # half's peak where the whole's is adds nothing)
            starts = [(A_k, A, b, True) for A_k, A, b in aligned]
            starts += [
                (A_k, A_k, b_half, False)
                for _, b_half in halves
                if np.hypot(*(b_half - start)) >= 1.0
                for A_k, _, _ in aligned
            ]
            fits = []
            part_seen = False  # whether any fit from the peak found a part to fit
            for A_start, A0, b0, done in starts:
                if not done and not part_seen:
                    # (no fit over a part from the peak at any size: no band stood out,
                    # or it covered the centre or half the template. The halves' peaks,
                    # about the same place, fare the same: the same tracks on both
                    # splits without their fits, which were most of the time on the
                    # frames of a target whose centre stays hidden)
                    break
                self.A, self.b = A0.copy(), b0.copy()
                seen = self._fit_seen_part(roi, origin, aligned=done)
                part_seen = part_seen or seen is not None
                if (
                    seen is not None
                    and seen[0] <= bar
                    and seen[1] >= OCCLUDED_MIN_CORRELATION
                    and self._sane(seen[0], A_start)
                ):
                    fits.append((seen[0], self.A, self.b, seen[2]))
            if not fits:
                self.A, self.b, self.lut = saved
                return False
            residual, self.A, self.b, rise_from = min(fits, key=lambda f: f[0])
            part_fix = True
        self._a_hist = []
        self._misses = 0
        self._residuals = []  # the target may look otherwise now
        self._sizes = []  # ... and its size is this fix's, not one from before
        self._clean = (stamp_s, self._log_size())
        if self.status == WIDE_SEARCH:
            self._coast = (0.0, 0.0, stamp_s)  # (the vehicle stopped for the sweep)
        # (recovering, the vehicle went on: the motion at the loss still holds)
        az, el = self.lut.view.pixel_to_direction_fast(*self.b)
        self.kf = DirectionFilter(float(az), float(el), stamp_s)
        self._last_good_s = stamp_s
        self._last_residual = (rise_from, stamp_s)
        self._part_fix = part_fix
        self._sweep_residual = residual
        self.status = TRACKING
        self._wide = None
        return True

    def _new_wide_search(self, stamp_s: float) -> WideSearch:
        """The sweep's sector tables, about the prediction (made when a recovery's or a
        wide search's sweep starts, kept while it goes on; each sector's maps are made the
        first time it is searched)."""
        az0, el0 = (float(v) for v in ray_to_direction(self.lut.view.pixel_to_ray(self.b)))
        return self._new_sweep(az0, el0, self._scale(), stamp_s)

    def _new_sweep(self, az0: float, el0: float, scale: float, stamp_s: float) -> WideSearch:
        """Sector tables about (az0, el0) rad, sampled at `scale` view pixels (the
        template's spacing)."""
        return WideSearch(
            self.camera,
            self.lut.view,
            az0,
            el0,
            scale,
            self.n,
            self._search_samples(scale),
            self.params.wide_sector_deg,
            stamp_s,
        )

    def _wide_candidate(self, peaks):
        """(rho, sector, ray) of the peak to try, or (best rho, None, None): none where a
        look-alike should be; one near the prediction before a better one farther off."""
        p = self.params
        good = [
            (rho, sec, _unit(sec.centre_ray(loc, self.n)))
            for rho, sec, loc in peaks
            if rho >= WIDE_MIN_CORRELATION  # (the rays of those only: a ray costs as a peak)
        ]
        good = [g for g in good if not self._is_lookalike(g[2])]
        best_rho = max((pk[0] for pk in peaks), default=-1.0)
        if not good:
            return best_rho, None, None
        home = _unit(self.lut.view.pixel_to_ray(self.b))  # the prediction, as it moves
        near_cos = math.cos(math.radians(p.wide_near_deg))
        near = [g for g in good if float(g[2] @ home) >= near_cos]
        return max(near or good, key=lambda g: g[0])

    # ----------------------------------------------------------------- state
    def _state(
        self,
        status: str,
        stamp_s: float,
        residual: float,
        rho: float,
        dt: float,
        box,
        phases=(0.0, 0.0, 0.0),
    ) -> TrackState:
        view = self.lut.view
        corners = self.designated_corners()
        # corners, centre, edge midpoints (top, right, bottom, left) as camera-frame rays
        cam = np.empty((9, 3))
        cam[:, :2] = _STATE_POINTS @ corners
        cam[4, :2] = self.b
        cam[:, 0] -= (view.width - 1) / 2.0
        cam[:, 1] -= (view.height - 1) / 2.0
        cam[:, 2] = view.f
        rays = cam @ view.rotation
        angles = np.empty((9, 2))  # az, el
        np.arctan2(rays[:, 1], rays[:, 0], out=angles[:, 0])
        np.arctan2(rays[:, 2], np.hypot(rays[:, 0], rays[:, 1]), out=angles[:, 1])
        top, right, bottom, left = rays[5:].tolist()
        # the larger of the angles across (left-right, top-bottom): the smaller cosine
        across = math.acos(max(-1.0, min(1.0, cosine(right, left), cosine(top, bottom))))
        az, el = angles[4].tolist()
        return TrackState(
            status,
            stamp_s,
            az,
            el,
            angles[:4],
            corners,
            box,
            view,
            residual,
            rho,
            box_size(corners),
            across,
            dt,
            tuple(phases),
        )


def _off_axis_rad(box, view: VirtualView) -> float:
    """The largest angle (rad) between the view's axis and a corner of box (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = box
    cx, cy = (view.width - 1) / 2.0, (view.height - 1) / 2.0
    r = math.hypot(max(abs(x0 - cx), abs(x1 - cx)), max(abs(y0 - cy), abs(y1 - cy)))
    return math.atan2(r, view.f)


def _error_over(w: np.ndarray, T: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """The error of every sample of patch w against template T (flat), each normalised
    over the samples in ref (bool) only."""
    w_ref, T_ref = w[ref], T[ref]
    e = (w - w_ref.mean()) / max(float(w_ref.std()), 1e-6)
    return e - (T - T_ref.mean()) / max(float(T_ref.std()), 1e-6)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _reach(b: Band) -> tuple[int, int]:
    """The columns a band touches: its core and its glow."""
    if b.glow is None:
        return b.u0, b.u1
    return min(b.u0, b.glow_u0), max(b.u1, b.glow_u0 + len(b.glow))


class TrackerGroup:
    """Several templates tracked in the same frames, sharing the frame's blooming work."""

    def __init__(self, trackers: list[TemplateTracker]) -> None:
        self.trackers = trackers

    def update(
        self, image: np.ndarray, stamp_s: float, yaw_rate_rad_s: float | None = None
    ) -> list[TrackState]:
        bands = find_bloomed_columns(image)
        return [t.update(image, stamp_s, yaw_rate_rad_s, bands) for t in self.trackers]


# the rows of _state's points from the four corners: the corners, (the centre, set
# apart), the edge midpoints top, right, bottom, left
_STATE_POINTS = np.array(
    [
        [1, 0, 0, 0],
        [0, 1, 0, 0],
        [0, 0, 1, 0],
        [0, 0, 0, 1],
        [0, 0, 0, 0],
        [0.5, 0.5, 0, 0],
        [0, 0.5, 0.5, 0],
        [0, 0, 0.5, 0.5],
        [0.5, 0, 0, 0.5],
    ]
)
