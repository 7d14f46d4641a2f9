"""One end-to-end run per scenario: record a short stretch, track it, a modest bar.

The full figures come from `make eval` (tests/bench/tracker_suite.py), reported in
docs/tracker.md; these only make sure no scenario silently breaks.
"""

import pytest

from drivers.sim.record import record
from tracking.evaluate import run_tracker, score_rows
from tracking.evaluation.sequence import load_sequence

# scenario: (seconds recorded, success at 1.5 deg at least[, false lock at most[, recovery
# at most, s]])
CASES = {
    "smooth_approach": (4.0, 0.9),
    "long_approach": (6.0, 0.8),
    "rough_terrain": (8.0, 0.8),
    "point_turn": (4.0, 0.8),
    "occlusion": (7.0, 0.8),
    "blooming": (4.0, 0.8),
    "lighting": (5.0, 0.9),
    "curb_drop": (7.0, 0.8),
    # hidden while the vehicle drives on; a copy of the poster 4.2 m beside it
    "occlusion_approach": (7.0, 0.9),
    "twin_approach": (7.0, 0.9),
    "twin_long_occlusion": (8.0, 0.85),  # hidden for over 2 s: the wide search runs
    # a turn begun behind a pillar carries the target 20 deg past the recovery's reach:
    # the sweep while recovering finds it
    "pole_turn_astronaut": (6.0, 0.85),
    # the camera poster comes out from behind a pole 15 deg from the held prediction,
    # its centre still hidden for 4 frames: the sweep while recovering must not take it
    # at a poorer fit than the recovery would (it did, at 0.34: false lock 0.093)
    "pole_weave_camera": (12.5, 0.8, 0.02),
    # a walker creeps over the coffee poster in a weave of blurred turns, whose residuals
    # keep every fix clean: averaged and re-cut into the template a little at a time, it
    # was followed (false lock 0.27, never re-found) until the first template's check
    "turn_blur_coffee": (7.0, 0.9, 0.02),
    # a turn behind a pillar; the rocket poster, dark, comes out with the pillar over a
    # third of it: the sweep's fit over the part seen, from each half's peak, re-locks
    # 0.6 s after the centre shows (the whole template's waited for the pillar to clear:
    # 1.13 s; success 0.551)
    "pole_turn_rocket": (6.0, 0.6),
    # the coffee poster behind a pillar in a turn: hidden, and re-locked, within a frame
    # of its centre point (the band's margin measured from the point, not from the
    # nearest sample, which had hidden it 1.5 samples early: 0.20 s to re-lock, 0.902)
    "pole_turn_coffee": (6.0, 0.95, 0.02, 0.1),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_scenario_end_to_end(name, tmp_path):
    given = CASES[name]
    seconds, bar, false_lock_bar, recovery_bar = given + (0.1, 1.0)[len(given) - 2 :]
    seq = load_sequence(record(name, tmp_path / name, duration_s=seconds, progress=False))
    s = score_rows(seq, run_tracker(seq))
    assert s.success_at_1_5 >= bar, (name, s)
    if s.false_lock is not None:
        assert s.false_lock <= false_lock_bar, (name, s.false_lock)
        assert all(r is not None and r <= recovery_bar for r in s.recovery_s), s.recovery_s
