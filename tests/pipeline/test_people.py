"""People found and the patient chosen (worker.pipeline.people, pose.follow): the rules on
known geometry. Real MediaPipe on real pixels is in test_people_real.py."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from worker.pipeline import people, people_files
from worker.pipeline.pose.base import BODY_INDEX, PoseSequence
from worker.pipeline.pose.follow import AWAY, NOT_PATIENT, PatientView, patient_view
from worker.pipeline.pose.selection import bridge_hand_gaps, fill_hand_gaps

W, H = 1920, 1080


def person(cx: float, width: float = 300.0, frontal: float = 0.9, cy: float = 500.0):
    """A seated person: shoulders ``width`` px wide at (cx, cy), head above them."""
    head = (cx - 0.35 * width, cy - 1.1 * width, cx + 0.35 * width, cy - 0.2 * width)
    box = (cx - 0.9 * width, head[1], cx + 0.9 * width, float(H))
    return people.Person(box, head, np.array([cx, cy]), width, frontal, 0.9)


def tracks_of(*rows: list[people.Person | None]) -> list[people.Track]:
    return [people.Track(list(r)) for r in rows]


def test_most_frontal_central_largest_person_is_the_patient() -> None:
    patient = person(1000, 320, 0.95)
    therapist = person(1450, 280, 0.3)  # turned towards the patient, a little aside
    tracks = tracks_of([patient] * 4, [therapist] * 4)
    c = people.choose_patient(tracks, (W, H))
    assert (c.index, c.rule, c.decided_by, c.wins) == (0, "frontal_central_largest", "frontal", 1)
    assert 0.2 < c.margin < 1 and c.scores[0] > c.scores[1]
    # Swap who is frontal and central: the choice follows.
    c = people.choose_patient(tracks_of([person(500, 280, 0.3)] * 4,
                                        [person(960, 320, 0.95)] * 4), (W, H))  # fmt: skip
    assert c.index == 1


def test_a_lead_that_flips_between_samples_is_not_a_clear_choice() -> None:
    # Two alike people; the one ahead on average leads on only 3 of the 4 samples, then 2.
    a = [person(900, 300), person(900, 300), person(900, 300), person(1100, 300)]
    b = [person(1060, 300), person(1060, 300), person(1060, 300), person(860, 300)]
    c = people.choose_patient(tracks_of(a, b), (W, H))
    assert c.index == 0 and c.wins == 0.75 and c.decided_by == "central"
    assert c.margin == pytest.approx(0.5 * (c.scores[0] - c.scores[1]) / c.scores[0], abs=2e-3)
    tie = people.choose_patient(tracks_of(a[:2] + a[3:] * 2, b[:2] + b[3:] * 2), (W, H))
    assert tie.wins == 0.5 and tie.margin == 0.0


def test_person_behind_the_box_wins_over_a_more_central_one() -> None:
    # The box is in front of the person at x = 1300, not the central one.
    box = np.array([[1050, 700], [1550, 700], [1600, 900], [1000, 900]], float)
    tracks = tracks_of([person(960, 320, 0.95)] * 3, [person(1300, 300, 0.6)] * 3)
    c = people.choose_patient(tracks, (W, H), box)
    assert (c.index, c.rule, c.decided_by) == (1, "behind_box", "box") and c.margin > 0.3


def test_one_person_and_nobody() -> None:
    c = people.choose_patient(tracks_of([person(900)] * 2), (W, H))
    assert (c.index, c.rule, c.margin) == (0, "only_person", 1.0)
    c = people.choose_patient([], (W, H))
    assert (c.index, c.rule) == (None, "none")


def test_grouping_follows_each_person_across_samples() -> None:
    a, b = person(700), person(1300)
    moved = person(760)
    groups = people.group([[a, b], [b, moved], [moved]])
    assert len(groups) == 2
    assert [p is not None for p in groups[0].at] == [True, True, True]
    assert groups[1].seen() == [0, 1]


def test_user_choice_by_index_and_by_point() -> None:
    tracks = tracks_of([person(700)] * 2, [person(1300)] * 2)
    assert people.pick_person(tracks, 1, None) == 1
    assert people.pick_person(tracks, None, (1290.0, 700.0)) == 1
    assert people.pick_person(tracks, None, (650.0, 300.0)) == 0
    assert people.pick_person(tracks, 7, None) is None  # no such person: automatic choice


def result_two() -> people.PeopleResult:
    tracks = tracks_of([person(900, 300)] * 3, [person(1400, 280)] * 3)
    frame = np.full((540, 960, 3), 90, np.uint8)
    return people.PeopleResult(np.array([0.5, 1.5, 2.5]), tracks, 0, "frontal_central_largest",
                               0.4, 1, frame, 0.5, [0.9, 0.5])  # fmt: skip


def body(cx: float, cy: float = 500.0, width: float = 300.0) -> np.ndarray:
    b = np.full((8, 2), np.nan)
    b[BODY_INDEX["right_shoulder"]] = (cx - width / 2, cy)
    b[BODY_INDEX["left_shoulder"]] = (cx + width / 2, cy)
    return b


def test_view_greys_the_neighbours_head_and_keeps_the_patients() -> None:
    res = result_two()
    view = patient_view(res, (W, H))
    assert isinstance(view, PatientView)
    rgb = np.full((540, 960, 3), 200, np.uint8)  # a frame at scale 0.5
    out, offset = view.prepare(rgb, 0.5)
    # Centred on the patient (x = 900 px -> 450 at this scale), 4 shoulder widths wide.
    assert out.shape[1] == pytest.approx(0.5 * 4 * 300, abs=2)
    assert offset[0] + out.shape[1] / 2 == pytest.approx(450, abs=2)
    therapist_head = np.array([1400, 500 - 0.65 * 280]) * 0.5 - offset
    patient_head = np.array([900, 500 - 0.65 * 300]) * 0.5 - offset
    x, y = therapist_head.astype(int)
    assert (out[y, x] == people.GREY).all()
    x, y = patient_head.astype(int)
    assert (out[y, x] == 200).all()
    # A patient near the left edge: the view stays centred on them, grey beyond the image.
    edge = people.PeopleResult(np.array([1.0]), tracks_of([person(200, 300)]), 0, "only_person",
                               1.0, 0)  # fmt: skip
    view = patient_view(edge, (W, H))
    assert view is not None
    out, offset = view.prepare(rgb, 0.5)
    assert offset[0] < 0 and (out[:, 0] == people.GREY).all() and (out[-1, -1] == 200).all()


def test_check_refuses_a_skeleton_on_the_neighbour() -> None:
    view = patient_view(result_two(), (W, H))
    assert view is not None
    assert view.check(body(920), 1.0) == ""
    assert view.check(body(1380), 1.0) == NOT_PATIENT
    assert view.check(body(900, cy=1100), 1.0) == AWAY
    assert view.check(np.full((8, 2), np.nan), 1.0) == ""  # nothing to judge


def test_gaps_up_to_three_frames_are_interpolated_not_longer() -> None:
    T = 12
    local = np.zeros((T, 21, 3))
    local[:, 12, 0] = np.arange(T) * 0.01  # the middle tip moves steadily
    image = np.zeros((T, 21, 2))
    found = np.ones(T, bool)
    found[[3, 4, 5]] = False  # 3 missing: filled
    found[8:12] = False  # at the end: nothing after it, never filled
    local[~found] = np.nan
    out_local, _, filled = fill_hand_gaps(local, image, found, max_gap=3)
    assert filled.tolist() == [False] * 3 + [True] * 3 + [False] * 6
    np.testing.assert_allclose(out_local[3:6, 12, 0], [0.03, 0.04, 0.05])
    assert fill_hand_gaps(local, image, found, max_gap=2)[2].sum() == 0


def test_bridged_frames_are_marked_and_never_scored() -> None:
    T = 6
    hand_world = np.zeros((T, 21, 3))
    hand_world[2] = np.nan
    score = np.ones(T)
    score[2] = 0.0
    seq = PoseSequence(
        times_s=np.arange(T) / 30, body_world=np.zeros((T, 8, 3)),
        body_image=np.zeros((T, 8, 2)), body_visibility=np.ones((T, 8)),
        hand_world=hand_world, hand_image=np.zeros((T, 21, 2)), hand_score=score,
        notes=("", "", "no hand detected", "", "", ""), hand="right", backend="test",
        image_size=(W, H),
    )  # fmt: skip
    out = bridge_hand_gaps(seq, 3)
    assert np.isfinite(out.hand_world[2]).all() and out.hand_score[2] == 0.0
    assert out.notes[2].startswith("hand interpolated") and out.notes[1] == ""


def test_people_json_and_summary_block(tmp_path: Path) -> None:
    res = result_two()
    (tmp_path / "summary.json").write_text(json.dumps({"schema": "x", "hand": "right"}))
    people_files.write_people(res, tmp_path)
    data = json.loads((tmp_path / "people.json").read_text())
    assert data["patient"] == 0 and data["rule"] == "frontal_central_largest"
    assert [p["patient"] for p in data["people"]] == [True, False]
    assert data["people"][1]["box"][0] == pytest.approx(1400 - 0.9 * 280)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["people"] == {"count": 2, "patient": 0, "rule": "frontal_central_largest",
                                 "margin": 0.4, "clear": True, "decided_by": "",
                                 "wins": 1.0}  # fmt: skip
    assert summary["hand"] == "right"
    assert (tmp_path / "people_frame.jpg").is_file()


def test_cli_person_options() -> None:
    import argparse

    from app.commands import analyze

    parser = argparse.ArgumentParser()
    analyze.register(parser.add_subparsers())
    args = parser.parse_args(["analyze", "v.mp4", "--hand", "left", "--person-at", "812,344.5"])
    assert args.person_at == (812.0, 344.5) and args.person is None
    assert parser.parse_args(["analyze", "v.mp4", "--hand", "left", "--person", "1"]).person == 1
    with pytest.raises(SystemExit):  # one or the other
        parser.parse_args(["analyze", "v.mp4", "--hand", "left", "--person", "1",
                           "--person-at", "1,2"])  # fmt: skip
    with pytest.raises(SystemExit):
        parser.parse_args(["analyze", "v.mp4", "--hand", "left", "--person-at", "left"])


def test_an_unclear_choice_is_flagged_with_its_reason() -> None:
    from dataclasses import replace

    from worker.pipeline.pose.base import PoseFrame
    from worker.pipeline.pose.follow import people_warnings

    pose = PoseSequence.stack([(0.0, PoseFrame.empty(""))], "right", "test", (W, H))
    unclear = replace(result_two(), margin=0.02, decided_by="central", wins=0.667)
    (line,) = people_warnings(unclear, pose)
    assert "mostly for being central" in line and "ahead on only 67% of the sampled" in line
    (line,) = people_warnings(replace(unclear, wins=1.0), pose)
    assert "not a clear choice: only a little ahead" in line
    assert "a clear choice)" in people_warnings(replace(unclear, margin=0.4), pose)[0]
