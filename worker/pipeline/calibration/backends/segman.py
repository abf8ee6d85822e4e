"""SegMAN box segmenter (paper §2.2): a 3-class semantic segmentation model run through mmseg.

Needs the SegMAN code (an mmsegmentation 0.x project: ``mmseg.apis.init_segmentor`` /
``inference_segmentor``), its config file and the BBT fine-tuned checkpoint (3 classes:
0 background, 1 front face, 2 rest of box) on local disk. Nothing is downloaded. Install it on a
GPU worker (Python 3.10, torch 2.1, mmcv-full) and point ``config_path`` / ``checkpoint_path``
at the files.
"""

from __future__ import annotations

import importlib
import logging
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from worker.pipeline.errors import BackendUnavailableError

log = logging.getLogger(__name__)

N_CLASSES = 3


def _mmseg_api() -> ModuleType:
    try:
        return importlib.import_module("mmseg.apis")
    except ImportError as exc:
        raise BackendUnavailableError(
            "The SegMAN box segmenter needs the SegMAN / mmsegmentation package, which is not "
            "installed here. Install it on the GPU worker, or use the default segmenter "
            "(wood_color)."
        ) from exc


class SegmanSegmenter:
    """BoxSegmenter backed by a fine-tuned SegMAN checkpoint.

    Args:
        config_path: the model's mmseg config (.py).
        checkpoint_path: the fine-tuned weights (.pth), 3 classes.
        device: torch device string, e.g. "cuda:0".
        api: the ``mmseg.apis`` module (injected in tests); imported when None.
    """

    name = "segman"

    def __init__(
        self,
        config_path: str | Path | None = None,
        checkpoint_path: str | Path | None = None,
        device: str = "cuda:0",
        api: Any = None,
    ) -> None:
        for label, p in (("config", config_path), ("checkpoint", checkpoint_path)):
            if p is None or not Path(p).is_file():
                raise BackendUnavailableError(
                    f"The SegMAN {label} file was not found ({p or 'not configured'}). Put the "
                    "BBT fine-tuned SegMAN config and checkpoint on this machine and configure "
                    "their paths."
                )
        self._api = api or _mmseg_api()
        self.model = self._api.init_segmentor(str(config_path), str(checkpoint_path), device=device)
        log.info("SegMAN loaded from %s on %s", checkpoint_path, device)

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (H, W) uint8 in {0, 1, 2}."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"rgb must be (H, W, 3), got {rgb.shape}")
        bgr = np.ascontiguousarray(rgb[..., ::-1])  # mmseg loads images as BGR
        result = self._api.inference_segmentor(self.model, bgr)
        seg = np.asarray(result[0] if isinstance(result, list | tuple) else result)
        if seg.shape != rgb.shape[:2]:
            raise BackendUnavailableError(
                f"SegMAN returned a {seg.shape} mask for a {rgb.shape[:2]} frame."
            )
        if seg.size and (seg.min() < 0 or seg.max() >= N_CLASSES):
            raise BackendUnavailableError(
                f"SegMAN returned class ids outside 0..{N_CLASSES - 1}; is this the 3-class BBT "
                "checkpoint?"
            )
        return seg.astype(np.uint8)
