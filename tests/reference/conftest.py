"""A small synthetic healthy reference, built once per session (UMAP JIT-compiles once).

It stores phase labels (from each member's own movement analysis, as ``bbt analyze`` writes
movement.json), so the per-phase scores can be tested against it; the overall score does not
depend on them.
"""

from __future__ import annotations

import numpy as np
import pytest

from worker.pipeline import movement, reference, synth

REF_SEED = 100  # reference subjects
TEST_SEED = 200  # held-out subjects: a different seed, so different people
N_SUBJECTS = 12
SECONDS = 20.0


def members(seed: int, n: int, seconds: float = SECONDS) -> list:
    recs = [synth.synthetic_recording(seed, i, duration_s=seconds) for i in range(n)]
    return [
        (reference.MemberRecording(r.subject.subject_id, r.recording_id, True), r.table())
        for r in recs
    ]


def labels_of(rec: synth.SyntheticRecording) -> np.ndarray:
    """(T,) phase codes of a synthetic recording's rows, from its movement analysis (what
    ``reference.read_phase_labels`` reads back from the movement.json of its folder)."""
    found = movement.analyse_pose(rec.pose, rec.pitch_deg).as_dict()
    return reference.labels_from_movement(rec.angles.times_s, found)


@pytest.fixture(scope="session")
def healthy_members() -> list:
    return members(REF_SEED, N_SUBJECTS)


@pytest.fixture(scope="session")
def healthy_phases() -> list[np.ndarray]:
    """Each healthy member's phase labels, members order."""
    return [
        labels_of(synth.synthetic_recording(REF_SEED, i, duration_s=SECONDS))
        for i in range(N_SUBJECTS)
    ]


@pytest.fixture(scope="session")
def ref(healthy_members: list, healthy_phases: list[np.ndarray]) -> reference.Reference:
    from worker.pipeline import scoring

    built = reference.build_reference(healthy_members, version="test-ref", phases=healthy_phases)
    scoring.warm_up(built)
    return built
