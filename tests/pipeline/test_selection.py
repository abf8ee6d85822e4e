"""Patient and tested-hand rules (worker.pipeline.pose.selection, .forearm)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from worker.pipeline.pose.base import BODY_INDEX
from worker.pipeline.pose.forearm import (
    OFF_FOREARM,
    arm_seen_by_hand,
    continues_forearm,
    forearm_place,
    off_forearm,
    within_reach,
)
from worker.pipeline.pose.redetect import Redetector
from worker.pipeline.pose.selection import (
    PatientTrack,
    SelectionParams,
    pick_tested_hand,
    reacquire_box,
)


def body_at(cx: float, cy: float = 400.0, width: float = 200.0) -> np.ndarray:
    """(8, 2) px: shoulders ±width/2 around (cx, cy); wrists below and outside them."""
    b = np.zeros((8, 2))
    # The person faces the camera: their right shoulder is on the image's left.
    b[BODY_INDEX["right_shoulder"]] = (cx - width / 2, cy)
    b[BODY_INDEX["left_shoulder"]] = (cx + width / 2, cy)
    b[BODY_INDEX["right_elbow"]] = (cx - width * 0.7, cy + 150)
    b[BODY_INDEX["left_elbow"]] = (cx + width * 0.7, cy + 150)
    b[BODY_INDEX["right_wrist"]] = (cx - width * 0.6, cy + 280)
    b[BODY_INDEX["left_wrist"]] = (cx + width * 0.6, cy + 280)
    b[BODY_INDEX["right_hip"]] = (cx - width * 0.4, cy + 350)
    b[BODY_INDEX["left_hip"]] = (cx + width * 0.4, cy + 350)
    return b


VIS = np.ones(8)


def test_patient_is_locked_and_a_jump_to_another_person_is_refused() -> None:
    track = PatientTrack(image_width=1920)
    assert track.accept(body_at(960), VIS)
    assert track.accept(body_at(990), VIS)  # small movement: same person
    assert not track.accept(body_at(1600), VIS)  # the therapist beside them
    assert track.accept(body_at(970), VIS)  # patient again: track was kept


def test_first_person_must_be_central() -> None:
    track = PatientTrack(image_width=1920)
    assert not track.accept(body_at(150), VIS)  # someone at the edge is not taken as patient
    assert track.accept(body_at(1000), VIS)


def test_hand_goes_to_the_nearest_pose_wrist_not_the_model_label() -> None:
    body = body_at(960)
    right_wrist = body[BODY_INDEX["right_wrist"]]
    left_wrist = body[BODY_INDEX["left_wrist"]]
    hands = np.array([left_wrist + np.array([5, 5]), right_wrist + np.array([-8, 3])])
    assert pick_tested_hand(hands, body, VIS, "right", 200.0) == 1
    assert pick_tested_hand(hands, body, VIS, "left", 200.0) == 0


def test_a_far_hand_is_not_the_tested_hand() -> None:
    body = body_at(960)
    therapist_hand = np.array([[1700.0, 700.0]])
    assert pick_tested_hand(therapist_hand, body, VIS, "left", 200.0) is None


def test_invisible_tested_wrist_gives_no_hand() -> None:
    body = body_at(960)
    vis = VIS.copy()
    vis[BODY_INDEX["right_wrist"]] = 0.0
    hands = np.array([body[BODY_INDEX["right_wrist"]]])
    assert pick_tested_hand(hands, body, vis, "right", 200.0) is None


def test_hand_crop_is_around_the_tested_wrist_and_clipped() -> None:
    from worker.pipeline.pose.selection import hand_crop_box

    body = body_at(960)
    box = hand_crop_box(body, VIS, "right", 200.0, (1920, 1080))
    assert box is not None
    x0, y0, x1, y1 = box
    wrist = body[BODY_INDEX["right_wrist"]]
    assert x0 < wrist[0] < x1 and y0 < wrist[1] < y1
    assert x1 - x0 == y1 - y0 == 280  # 1.4 shoulder widths
    # Near the border the square is cut to the image.
    edge = body_at(960, cy=700)
    x0, y0, x1, y1 = hand_crop_box(edge, VIS, "left", 200.0, (1920, 1080)) or (0, 0, 0, 0)
    assert y1 == 1080 and x1 > x0
    vis = VIS.copy()
    vis[BODY_INDEX["left_wrist"]] = 0.0
    assert hand_crop_box(body, vis, "left", 200.0, (1920, 1080)) is None


def test_the_hand_continuing_the_forearm_wins_over_a_nearer_gripping_hand() -> None:
    """Issue 10: a therapist grips the patient's wrist from above; their hand lies nearer the
    pose wrist than the patient's own hand, but points along the therapist's forearm."""
    body = body_at(960)
    wrist = body[BODY_INDEX["right_wrist"]]
    forearm = wrist - body[BODY_INDEX["right_elbow"]]  # pointing down and a little inwards
    u = forearm / np.linalg.norm(forearm)
    patient_wrist = wrist + 45 * u
    patient_mcp = patient_wrist + 60 * u  # the palm goes on from the forearm
    grip_wrist = wrist + np.array([5.0, -28.0])  # above the wrist, nearer it
    grip_mcp = grip_wrist + np.array([70.0, 5.0])  # pointing across the forearm
    wrists = np.array([grip_wrist, patient_wrist])
    mcps = np.array([grip_mcp, patient_mcp])
    assert pick_tested_hand(wrists, body, VIS, "right", 200.0) == 0  # nearest: the therapist's
    assert pick_tested_hand(wrists, body, VIS, "right", 200.0, hand_mcps=mcps) == 1


def test_a_hand_further_along_the_forearm_is_accepted_pointing_on() -> None:
    # A pose wrist stuck on a brace lags behind: the hand 0.9 shoulder widths further on.
    body = body_at(960)
    wrist = body[BODY_INDEX["left_wrist"]]
    u = wrist - body[BODY_INDEX["left_elbow"]]
    u = u / np.linalg.norm(u)
    far = np.array([wrist + 180 * u])
    assert pick_tested_hand(far, body, VIS, "left", 200.0) is None
    assert pick_tested_hand(far, body, VIS, "left", 200.0, hand_mcps=far + 50 * u) == 0
    # The same spot pointing back towards the elbow is not a continuation.
    assert pick_tested_hand(far, body, VIS, "left", 200.0, hand_mcps=far - 50 * u) is None


def test_reacquire_box_lies_beyond_the_wrist() -> None:
    from worker.pipeline.pose.selection import reacquire_box

    wrist, elbow = np.array([500.0, 500.0]), np.array([500.0, 300.0])
    box = reacquire_box(wrist, elbow, np.array([[495.0, 560.0], [510.0, 565.0]]), (1920, 1080))
    assert box is not None
    x0, y0, x1, y1 = box
    assert y0 < 500 < (y0 + y1) / 2 < y1 and x0 < 500 < x1
    assert reacquire_box(wrist, np.array([np.nan, np.nan]), None, (1920, 1080)) is None


def test_the_hand_track_holds_when_the_pose_wrist_jumps_to_a_neighbours_hand() -> None:
    """Composite B (issue 10): a second person raises her hand just above the patient's; Pose
    moves the patient's wrist onto it while the patient's own hand, where the track was on
    the previous frame, is 0.6 shoulder widths below the pose wrist."""
    body = body_at(960)
    wrist = body[BODY_INDEX["right_wrist"]]
    u = wrist - body[BODY_INDEX["right_elbow"]]
    u = u / np.linalg.norm(u)
    neighbour = wrist + np.array([4.0, -8.0])  # where the pose wrist went
    patient = wrist + 125 * u  # her own hand, along the same line
    wrists, mcps = np.array([neighbour, patient]), np.array([neighbour + 60 * u, patient + 60 * u])
    previous = patient - 12 * u  # the track on the previous frame
    assert pick_tested_hand(wrists, body, VIS, "right", 200.0, hand_mcps=mcps) == 0
    assert pick_tested_hand(wrists, body, VIS, "right", 200.0, hand_mcps=mcps,
                            previous=previous) == 1  # fmt: skip
    # Only her hand in the square, beyond the gap from the pose wrist: kept by the track alone.
    alone = np.array([wrist + 140 * u])
    assert pick_tested_hand(alone, body, VIS, "right", 200.0) is None
    assert pick_tested_hand(alone, body, VIS, "right", 200.0, previous=previous) == 0
    # A track further than max_step from every hand gives way to the pose rule.
    far = patient + 200 * u
    assert pick_tested_hand(wrists, body, VIS, "right", 200.0, hand_mcps=mcps,
                            previous=far) == 0  # fmt: skip


def _hand_along(body: np.ndarray, offset_px: float, side: str = "right") -> np.ndarray:
    """(21, 2) px: a hand whose wrist lies ``offset_px`` along the forearm from the pose wrist
    (negative = back toward the elbow), its palm pointing on along the forearm."""
    wrist, elbow = body[BODY_INDEX[f"{side}_wrist"]], body[BODY_INDEX[f"{side}_elbow"]]
    u = (wrist - elbow) / np.linalg.norm(wrist - elbow)
    hand = np.repeat((wrist + offset_px * u)[None], 21, axis=0)
    hand[1:] += np.linspace(10, 90, 20)[:, None] * u  # fingers on along the forearm
    return hand


def test_a_hand_slid_down_the_forearm_is_refused_with_the_reason() -> None:
    body = body_at(960)  # right forearm: elbow (820, 550) -> wrist (840, 680), 131.5 px
    slid = _hand_along(body, -90.0)  # 0.68 forearm lengths behind the pose wrist
    why = off_forearm(slid[0], body, "right")
    assert why.startswith(OFF_FOREARM) and "0.68 forearm lengths behind" in why
    assert off_forearm(_hand_along(body, -0.15 * 131.5)[0], body, "right") == ""  # within 0.2
    assert off_forearm(_hand_along(body, 60.0)[0], body, "right") == ""  # further on: allowed
    # Without an elbow there is no forearm to judge against.
    body[BODY_INDEX["right_elbow"]] = np.nan
    assert off_forearm(slid[0], body, "right") == ""


def test_the_hand_found_on_the_forearm_vouches_for_a_half_seen_arm() -> None:
    body = body_at(960)
    wi, ei = BODY_INDEX["right_wrist"], BODY_INDEX["right_elbow"]
    vis = np.ones(8)
    vis[wi], vis[ei] = 0.46, 0.43  # a brace over the forearm, the elbow below the picture
    hand = _hand_along(body, 10.0)
    seen = arm_seen_by_hand(vis, body, hand, 0.95, "right", 200.0)
    assert seen[wi] == 0.5 and seen[ei] == 0.5 and seen[0] == 1.0
    # A thumbs-up fist: its palm lies across the forearm, still raised.
    across = hand.copy()
    across[9] = hand[0] + np.array([80.0, -10.0])
    assert arm_seen_by_hand(vis, body, across, 0.95, "right", 200.0)[wi] == 0.5
    # Not raised: an unsure hand, a hand pointing back up the forearm, a far hand, an arm the
    # pose lost.
    assert (arm_seen_by_hand(vis, body, hand, 0.4, "right", 200.0) == vis).all()
    back = hand.copy()
    back[9] = 2 * hand[0] - hand[9]
    assert (arm_seen_by_hand(vis, body, back, 0.95, "right", 200.0) == vis).all()
    far = hand + np.array([130.0, 0.0])  # 0.65 shoulder widths off the pose wrist
    assert (arm_seen_by_hand(vis, body, far, 0.95, "right", 200.0) == vis).all()
    lost = vis.copy()
    lost[ei] = 0.2
    assert arm_seen_by_hand(lost, body, hand, 0.95, "right", 200.0)[ei] == 0.2
    off = SelectionParams(arm_from_hand=False)
    assert (arm_seen_by_hand(vis, body, hand, 0.95, "right", 200.0, off) == vis).all()


def test_a_hand_redetected_is_taken_only_where_it_continues_the_forearm() -> None:
    """After an off-forearm refusal (issue 10): a hand placed on the forearm line, pointing on,
    its palm as long as the recent one, is taken; placed behind, beside, pointing back, or a
    palm of another size, it is refused with the reason."""
    body = body_at(960)  # right forearm: elbow (820, 550) -> wrist (840, 680), 131.5 px
    wrist, elbow = body[BODY_INDEX["right_wrist"]], body[BODY_INDEX["right_elbow"]]
    fore = float(np.linalg.norm(wrist - elbow))
    u = (wrist - elbow) / np.linalg.norm(wrist - elbow)
    n = np.array([-u[1], u[0]])  # across the forearm
    on = _hand_along(body, 0.5 * fore)  # a pose wrist lagging on a covered fist
    palm = float(np.linalg.norm(on[9] - on[0]))  # 43.7 px
    along, across, cos, length = forearm_place(on, body, "right")
    assert np.isclose(along, 0.5) and np.isclose(across, 0.0) and np.isclose(cos, 1.0)
    assert np.isclose(length, palm)
    assert continues_forearm(on, body, "right", palm) == ""
    assert continues_forearm(on, body, "right", 2.0 * palm) == ""  # a fist seen end-on
    assert continues_forearm(_hand_along(body, -0.15 * fore), body, "right", palm) == ""
    assert continues_forearm(on + 0.1 * fore * n, body, "right", palm) == ""
    # Refused: slid down the forearm, far ahead, off its line, pointing back up the forearm,
    # a palm far longer or shorter than the hand's (another hand), no palm length known.
    why = continues_forearm(_hand_along(body, -0.4 * fore), body, "right", palm)
    assert why == "wrist -0.40 forearm lengths along the forearm"
    assert "along" in continues_forearm(_hand_along(body, 1.0 * fore), body, "right", palm)
    assert "off the forearm" in continues_forearm(on + 0.25 * fore * n, body, "right", palm)
    back = on.copy()
    back[1:] = 2 * on[0] - on[1:]
    assert "cosine -1.00" in continues_forearm(back, body, "right", palm)
    assert "times its recent length" in continues_forearm(on, body, "right", 0.5 * palm)
    assert "times its recent length" in continues_forearm(on, body, "right", 5.0 * palm)
    assert continues_forearm(on, body, "right", None) == "no recent palm length"
    body[BODY_INDEX["right_elbow"]] = np.nan
    assert continues_forearm(on, body, "right", palm) == "forearm not placed"


def test_a_hand_redetected_must_be_within_reach_of_the_last_hand() -> None:
    """Composites A/B: the pose wrist jumped onto a neighbour's hand 0.7 shoulder widths from
    the patient's hand of the frame before; re-detected there, it is out of reach."""
    last = np.array([500.0, 500.0])
    assert within_reach(last + np.array([60.0, 0.0]), last, 1, 200.0) == ""  # 0.3 shoulder widths
    why = within_reach(last + np.array([140.0, 0.0]), last, 1, 200.0)
    assert why == "wrist 0.70 shoulder widths from the last hand, 1 frames before"
    assert within_reach(last + np.array([140.0, 0.0]), last, 2, 200.0) == ""  # reach 0.9
    assert within_reach(last, None, 1, 200.0) == "no hand measured before"


class _FakeHands:
    """Stands in for a static MediaPipe Hands: finds ``hand`` (21, 2) px when given the crop
    ``box`` (x0, y0, x1, y1) px of it, nothing otherwise; counts its calls."""

    def __init__(self, hand: np.ndarray | None = None, box: tuple[int, ...] = (0, 0, 1, 1)):
        self.hand, self.box, self.calls = hand, box, 0

    def process(self, rgb: np.ndarray) -> SimpleNamespace:
        self.calls += 1
        x0, y0, x1, y1 = self.box
        if self.hand is None or rgb.shape[:2] != (y1 - y0, x1 - x0):
            return SimpleNamespace(multi_hand_landmarks=None)
        norm = (self.hand - (x0, y0)) / (x1 - x0, y1 - y0)
        points = [SimpleNamespace(x=x, y=y, z=0.0) for x, y in norm]
        return SimpleNamespace(
            multi_hand_landmarks=[SimpleNamespace(landmark=points)],
            multi_hand_world_landmarks=[SimpleNamespace(landmark=points)],
            multi_handedness=[SimpleNamespace(classification=[SimpleNamespace(score=0.7)])],
        )

    def close(self) -> None:
        pass


def test_the_redetection_looks_at_most_redetect_looks_times_a_refused_run() -> None:
    """Cost bound (issue 10): a run of refused frames gets ``redetect_looks`` looks (two Hands
    calls each when nothing is found); a hand the tracking finds starts a new run, a hand the
    re-detection found does not."""
    body, rgb, knuckles = body_at(960), np.zeros((1080, 1920, 3), np.uint8), np.full((3, 2), np.nan)
    fake = _FakeHands()
    redetect = Redetector(fake, SelectionParams(redetect_looks=3))
    for _ in range(5):
        assert redetect.look(rgb, knuckles, body, "right", 200.0) is None
        redetect.measured(None)
    assert fake.calls == redetect.calls == 6
    redetect.measured(_hand_along(body, 0.0), redetected=True)
    assert redetect.look(rgb, knuckles, body, "right", 200.0) is None and fake.calls == 6
    redetect.measured(_hand_along(body, 0.0))
    assert redetect.look(rgb, knuckles, body, "right", 200.0) is None and fake.calls == 8


def test_the_redetection_takes_a_hand_that_continues_the_forearm() -> None:
    """The hand found in the pose's hand region, half a forearm on past a lagging pose wrist,
    is taken; with no palm length measured before, nothing is."""
    body, rgb, knuckles = body_at(960), np.zeros((1080, 1920, 3), np.uint8), np.full((3, 2), np.nan)
    wrist, elbow = body[BODY_INDEX["right_wrist"]], body[BODY_INDEX["right_elbow"]]
    on = _hand_along(body, 0.5 * float(np.linalg.norm(wrist - elbow)))
    box = reacquire_box(wrist, elbow, knuckles, (1920, 1080))
    assert box is not None
    redetect = Redetector(_FakeHands(on, box), SelectionParams())
    assert redetect.look(rgb, knuckles, body, "right", 200.0) is None  # no palm known yet
    redetect.measured(_hand_along(body, 0.0))
    found = redetect.look(rgb, knuckles, body, "right", 200.0)
    assert found is not None and np.allclose(found[0], on, atol=1.0) and found[2] == 0.7
