"""A small synthetic healthy reference, built once per session (UMAP JIT-compiles once)."""

from __future__ import annotations

import pytest

from worker.pipeline import reference, synth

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


@pytest.fixture(scope="session")
def healthy_members() -> list:
    return members(REF_SEED, N_SUBJECTS)


@pytest.fixture(scope="session")
def ref(healthy_members: list) -> reference.Reference:
    from worker.pipeline import scoring

    built = reference.build_reference(healthy_members, version="test-ref")
    scoring.warm_up(built)
    return built
