"""SegMAN box segmenter (paper §2.2): a 3-class semantic segmentation model run through mmseg.

Upstream is yunxiangfu2001/SegMAN (pinned ``UPSTREAM_COMMIT``), an mmsegmentation 0.30
project: ``segmentation/mmseg/apis/inference.py`` gives ``init_segmentor(config, checkpoint,
device='cuda:0')`` and ``inference_segmentor(model, img)``, which takes an image as loaded by
``mmcv.imread`` (BGR) and returns a list with one (H, W) map of class ids at the image's own
size (``rescale=True``). The BBT fine-tuned checkpoint has 3 classes: 0 background, 1 front
face, 2 rest of the box.

Its environment cannot be the worker's: SegMAN's README pins Python 3.10 and torch 2.1.2,
mmcv-full < 1.8 (mmseg's ``__init__`` *asserts* the mmcv version, an AssertionError rather
than an ImportError), natten built for torch 2.1 and a compiled selective-scan kernel, while
the project is Python 3.11 with torch 2.13. So the model runs in its own interpreter
(``python``), started once per worker by ``runner`` with ``child.py``; frames go in as BGR
arrays and masks come back. The mask checks below run here, in the worker.

Nothing is downloaded; without the environment, config or checkpoint the constructor raises
``BackendUnavailableError`` saying which one is missing.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from worker.pipeline.calibration.backends.runner import ChildSpec, gpu_env, shared_process
from worker.pipeline.errors import BackendUnavailableError

log = logging.getLogger(__name__)

N_CLASSES = 3
UPSTREAM = "yunxiangfu2001/SegMAN"
UPSTREAM_COMMIT = "9ced66ab27f23b0dbc1b0a2fe0ba42e133c55ac8"


def check_mask(seg: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """SegMAN's output for a frame of ``shape`` (H, W) -> (H, W) uint8 in {0, 1, 2}, or raise."""
    seg = np.squeeze(np.asarray(seg))
    if seg.shape != shape:
        raise BackendUnavailableError(f"SegMAN returned a {seg.shape} mask for a {shape} frame.")
    if seg.size and (seg.min() < 0 or seg.max() >= N_CLASSES):
        raise BackendUnavailableError(
            f"SegMAN returned class ids outside 0..{N_CLASSES - 1}; is this the 3-class BBT "
            "checkpoint?"
        )
    return seg.astype(np.uint8)


class SegmanSegmenter:
    """BoxSegmenter backed by a fine-tuned SegMAN checkpoint, in SegMAN's own environment.

    Args:
        config_path: the model's mmseg config (.py).
        checkpoint_path: the fine-tuned weights (.pth), 3 classes.
        python: the SegMAN environment's interpreter (e.g. ``/opt/envs/segman/bin/python``).
        repo_path: the SegMAN checkout (optional: its ``segmentation/`` goes first on the
            child's path; also tells ``bbt doctor`` which commit is used).
        device: ``"cuda"`` or ``"cuda:N"``; GPU N is given to the child as its only GPU
            (CUDA_VISIBLE_DEVICES), so upstream always sees ``cuda:0``.
        load_timeout_s: how long loading may take.
    """

    name = "segman"

    def __init__(
        self,
        config_path: str | Path | None = None,
        checkpoint_path: str | Path | None = None,
        python: str | Path | None = None,
        repo_path: str | Path | None = None,
        device: str = "cuda",
        load_timeout_s: float = 900.0,
    ) -> None:
        for label, p in (("config", config_path), ("checkpoint", checkpoint_path)):
            if p is None or not Path(p).is_file():
                raise BackendUnavailableError(
                    f"The SegMAN {label} file was not found ({p or 'not configured'}). Put the "
                    "BBT fine-tuned SegMAN config and checkpoint on this machine and configure "
                    "their paths (BBT_SEGMAN_CONFIG, BBT_SEGMAN_CHECKPOINT)."
                )
        if python is None:
            raise BackendUnavailableError(
                "SegMAN runs in its own Python 3.10 / torch 2.1.2 environment (it cannot be "
                "imported into the worker's); create it (README, 'GPU backends') and set "
                "BBT_SEGMAN_PYTHON to its interpreter, or use the default segmenter "
                "(wood_color)."
            )
        env = gpu_env(device, "SegMAN")
        options: dict[str, Any] = {
            "config_path": str(Path(config_path).resolve()),  # type: ignore[arg-type]
            "checkpoint_path": str(Path(checkpoint_path).resolve()),  # type: ignore[arg-type]
            "device": "cuda:0",  # the configured GPU is the child's only one (gpu_env)
        }
        if repo_path is not None:
            options["repo_path"] = str(Path(repo_path).resolve())
        self.repo_path = Path(repo_path) if repo_path is not None else None
        spec = ChildSpec(
            model="SegMAN",
            backend="segman",
            python=str(python),
            options=tuple(sorted(options.items())),
            env=env,
        )
        self._process = shared_process(spec, load_timeout_s=load_timeout_s)
        self.info = self._process.info
        log.info("SegMAN ready from %s (%s)", checkpoint_path, self.info)

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (H, W) uint8 in {0, 1, 2}."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"rgb must be (H, W, 3), got {rgb.shape}")
        bgr = np.ascontiguousarray(rgb[..., ::-1])  # mmseg loads images as BGR
        _, out = self._process.call("segment", {"bgr": bgr})
        return check_mask(out["mask"], (rgb.shape[0], rgb.shape[1]))
