"""The box confidence's edge-support ramp follows the evidence (``automatic.support_ramp``).

Known ramp values, the rule's cases, and two rendered tuning scenes (synthetic, ``scenes.WIDE``
seeds 365 and 470, 6 frames) where the one ramp for all was wrong: a learned mask on a small box
trusted 11° off, and a right colour-mask fit left untrusted.
"""

from __future__ import annotations

import pytest

from worker.pipeline.calibration import calibrate_frames
from worker.pipeline.calibration.automatic import (
    AUTO_TRUST_CONFIDENCE,
    EDGE_SUPPORT_FULL,
    EDGE_SUPPORT_RELAXED,
    EDGE_SUPPORT_STRICT,
    EDGE_SUPPORT_ZERO,
    box_confidence,
    support_ramp,
)
from worker.pipeline.calibration.boxfit import fit_confidence
from worker.pipeline.calibration.scenes import WIDE, render_scene

DEFAULT = (EDGE_SUPPORT_ZERO, EDGE_SUPPORT_FULL)


def conf(support: float, pitch: float | None, area: float, learned: bool = False,
         cut: bool = False, fit: float = 1.0) -> float:  # fmt: skip
    return box_confidence(fit, 1.0, cut, area, 2.0, support, pitch, learned)


@pytest.mark.parametrize(
    ("pitch", "area", "learned", "ramp"),
    [
        (30.0, 0.20, False, EDGE_SUPPORT_RELAXED),  # the colour mask, a moderate camera
        (47.9, 0.05, False, EDGE_SUPPORT_RELAXED),  # the colour mask: any size
        (48.0, 0.20, False, DEFAULT),  # steep: the rims fit several pitches
        (None, 0.20, False, DEFAULT),  # pitch not given: as before
        (30.0, 0.35, True, EDGE_SUPPORT_RELAXED),  # the learned mask on a big box
        (30.0, 0.20, True, DEFAULT),  # ... on a middling one
        (55.0, 0.35, True, DEFAULT),  # ... steep
        (30.0, 0.07, True, EDGE_SUPPORT_STRICT),  # ... on a small one: more support needed
        (57.0, 0.09, True, EDGE_SUPPORT_STRICT),
        (None, 0.09, True, EDGE_SUPPORT_STRICT),
    ],
)
def test_support_ramp_cases(
    pitch: float | None, area: float, learned: bool, ramp: tuple[float, float]
) -> None:
    assert support_ramp(pitch, area, learned) == ramp


def test_known_confidences() -> None:
    assert EDGE_SUPPORT_RELAXED == (0.30, 0.40) and EDGE_SUPPORT_STRICT == (0.40, 0.60)
    assert conf(0.35, 30.0, 0.2) == pytest.approx(0.5)  # halfway up the relaxed ramp
    assert conf(0.40, 30.0, 0.2) == 1.0
    assert conf(0.30, 30.0, 0.2) == 0.0
    assert conf(0.45, 55.0, 0.2) == pytest.approx(0.5)  # steep: the default ramp
    assert conf(0.45, None, 0.2) == pytest.approx(0.5)
    assert conf(0.50, 30.0, 0.07, learned=True) == pytest.approx(0.5)  # strict ramp
    assert conf(0.40, 30.0, 0.2, cut=True) == pytest.approx(0.75)  # cut by the frame
    assert conf(0.60, 30.0, 0.7) == 0.0  # the "box" fills the frame


def test_rule_cases_from_the_tuning_scenes() -> None:
    """Seed 365's fit (learned mask, 9 % of the frame, 57°, support 0.47): 11.4° off, trusted by
    the one ramp (0.52), not now. Seed 470's (colour mask, 30°, support 0.44): 2.4° off,
    untrusted before (0.45), trusted now."""
    old = box_confidence(fit_confidence(0.955), 1.0, False, 0.094, 2.0, 0.468)
    assert old >= AUTO_TRUST_CONFIDENCE
    assert conf(0.468, 56.9, 0.094, learned=True, fit=fit_confidence(0.955)) < 0.5
    assert box_confidence(fit_confidence(0.974), 1.0, False, 0.262, 2.0, 0.44) < 0.5
    assert conf(0.44, 30.1, 0.262, fit=fit_confidence(0.974)) >= AUTO_TRUST_CONFIDENCE


@pytest.mark.parametrize("seed", [365, 470])
def test_auto_calibration_uses_the_ramp_of_its_fit(seed: int) -> None:
    """The box method passes its pitch, box size and mask source to the ramp, says which ramp
    it used, and trusts no estimate more than 4° off."""
    scene = render_scene(seed, WIDE, n_frames=6)
    cal = calibrate_frames(list(enumerate(scene.frames)), "auto")
    d = cal.details
    assert cal.pitch_deg is not None
    ramp = support_ramp(cal.pitch_deg, d["box_area_frac"], d["colour_prior_took_table"])
    assert d["edge_support_ramp"] == list(ramp)
    assert not cal.trusted or abs(cal.pitch_deg - scene.camera.pitch_deg) <= 4.0
