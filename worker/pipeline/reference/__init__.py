"""Stage 5a, the healthy reference (DESIGN §3.5, paper §3.2): build it, save it, load it.

A reference version is built once from healthy recordings and never changes:

- PCA on the 14 finger angles of every valid healthy frame (``n_components`` = 9); the
  **feature** of a frame is [9 finger PCs, shoulder, elbow, wrist, trunk] — 13 values in
  degrees, unscaled (``pca``);
- the baseline **B**: for every healthy frame, the mean Euclidean distance to its k = 15
  nearest healthy frames of *other subjects* (leave-subject-out: adjacent frames of one video
  are near-duplicates), averaged over all healthy frames; and each healthy recording's own
  leave-subject-out score (mean distance of its frames / B), the distribution a new score is
  placed in (``baseline``, over the exact k-NN index of ``knn``);
- UMAP (n_neighbors 20, min_dist 0.2, fixed seed) fitted on the healthy features (at most
  ``umap_max_frames`` of them, an evenly strided subsample); new frames are placed against that
  fixed embedding (``worker.pipeline.embedding``), so coordinates are comparable across visits.

Modules: ``model`` (ReferenceParams, MemberRecording, Reference), ``pca``, ``knn``,
``baseline``, ``build`` (build_reference), ``phases`` (per-frame movement-phase labels and the
per-phase baselines B_p, issue 13), ``fileformat`` (the hash-checked file and the healthy-angle
sample). Scoring a recording against a reference is ``worker.pipeline.scoring``.
"""

from worker.pipeline.reference.baseline import healthy_baseline, leave_subject_out_distances
from worker.pipeline.reference.build import build_reference, common_filtering
from worker.pipeline.reference.fileformat import (
    FORMAT,
    HEALTHY_ANGLES,
    load_healthy_angles,
    load_reference,
    save_healthy_angles,
    save_reference,
    write_healthy_angles,
)
from worker.pipeline.reference.knn import NeighbourIndex, nn_index
from worker.pipeline.reference.model import (
    MemberRecording,
    MemberScore,
    Progress,
    Reference,
    ReferenceParams,
)
from worker.pipeline.reference.pca import FingerPCA, fit_pca, project
from worker.pipeline.reference.phases import (
    PHASE_CODES,
    PhaseBaseline,
    labels_from_movement,
    read_phase_labels,
)

__all__ = [
    "FORMAT",
    "HEALTHY_ANGLES",
    "PHASE_CODES",
    "FingerPCA",
    "MemberRecording",
    "MemberScore",
    "NeighbourIndex",
    "PhaseBaseline",
    "Progress",
    "Reference",
    "ReferenceParams",
    "build_reference",
    "common_filtering",
    "fit_pca",
    "healthy_baseline",
    "labels_from_movement",
    "leave_subject_out_distances",
    "load_healthy_angles",
    "load_reference",
    "nn_index",
    "project",
    "read_phase_labels",
    "save_healthy_angles",
    "save_reference",
    "write_healthy_angles",
]
