"""Which healthy recordings are in doubt for a reference, and what a reference's size means
(pure functions: known answers)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.services import reference_quality as q


def _doubts(**over: Any) -> list[str]:
    args: dict[str, Any] = {
        "trusted": True,
        "calibration": "aruco, confidence 0.90",
        "valid_fraction": 0.9,
        "duration_s": 60.0,
        "warnings": [],
        "hand": "right",
        "side": "dominant",
        "dominant_hand": "right",
        "synthetic_among_real": False,
    }
    return q.doubts(**{**args, **over})


def test_calibration_trust_reads_the_contract_and_old_summaries() -> None:
    # the new keys decide when present, whatever the confidence says
    assert q.calibration_trust({"trusted": False, "calibrated": True, "confidence": 0.9,
                                "reason": "marker seen in 3 frames"}) == (
        False, "marker seen in 3 frames")  # fmt: skip
    assert q.calibration_trust({"trusted": True, "calibrated": True, "confidence": 0.2})[0]
    # older summaries: calibrated and confidence >= 0.5
    assert q.calibration_trust({"calibrated": True, "confidence": 0.5, "method": "aruco"}) == (
        True, "aruco, confidence 0.50")  # fmt: skip
    trusted, why = q.calibration_trust({"calibrated": True, "confidence": 0.05, "method": "box"})
    assert not trusted and "0.05" in why and "below 0.5" in why
    trusted, why = q.calibration_trust({"calibrated": False, "confidence": 0.9})
    assert not trusted and "not calibrated" in why
    assert not q.calibration_trust({})[0]


def test_a_good_recording_has_no_doubt() -> None:
    assert _doubts() == []


@pytest.mark.parametrize(
    ("over", "needle"),
    [
        ({"trusted": False, "calibration": "confidence 0.05"}, "calibration not trusted"),
        ({"valid_fraction": 0.3}, "only 30% of frames tracked"),
        ({"duration_s": 12.0}, "12 s long"),
        ({"warnings": ["The left hand moved 3.1× more than the right hand: was the left hand "
                       "the one tested? If so, re-run with that hand."]}, "wrong hand suspected"),
        ({"hand": "left"}, "labelled dominant, but the left hand is this subject's non-dominant"),
        ({"synthetic_among_real": True}, "synthetic"),
    ],
)  # fmt: skip
def test_each_doubt_is_named(over: dict[str, Any], needle: str) -> None:
    found = _doubts(**over)
    assert len(found) == 1 and needle in found[0], found


def test_other_warnings_are_no_doubt() -> None:
    assert _doubts(warnings=["Another person was in view in 40 frames; those are excluded."]) == []
    assert _doubts(side=None, dominant_hand=None, hand="left") == []
    assert _doubts(valid_fraction=0.5, duration_s=20.0) == []  # the limits themselves pass


def test_subject_advice_levels() -> None:
    assert q.subject_advice(1).level == "error"
    few = q.subject_advice(3)
    assert few.level == "warning" and "Only 3 healthy subjects" in few.text and "48" in few.text
    assert q.subject_advice(12).level == "info" and "48" in q.subject_advice(12).text
    assert q.subject_advice(48).level == "ok"


def test_stability_leaves_each_subject_out() -> None:
    """B without subject s = mean frame distance of the others; scores move by B / B_s."""
    from app.services.reference_view import stability

    class Model:
        healthy_frame_distance = np.array([10.0, 10.0, 20.0, 20.0, 30.0, 30.0])
        healthy_subject = np.array([0, 0, 1, 1, 2, 2])
        B = 20.0
        healthy_scores = np.array([0.5, 1.0, 1.5])

    s = stability(Model())  # type: ignore[arg-type]
    assert s["b_low"] == pytest.approx(15.0) and s["b_high"] == pytest.approx(25.0)
    assert s["change_pct"] == pytest.approx(100 * (20 / 15 - 1))
    assert (s["healthy_min"], s["healthy_median"], s["healthy_max"]) == (0.5, 1.0, 1.5)
