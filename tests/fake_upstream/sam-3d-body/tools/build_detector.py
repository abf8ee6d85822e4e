"""Fake ``tools/build_detector.py`` (tests): the weights file is checked like detectron2 does."""

import os

from sam_3d_body import CALLS

URL = "https://dl.fbaipublicfiles.com/detectron2/ViTDet/COCO/cascade_mask_rcnn_vitdet_h/f328730692/model_final_f05665.pkl"


class HumanDetector:
    def __init__(self, name="vitdet", device="cuda", **kwargs):
        path = kwargs.get("path", "")
        checkpoint = URL if path == "" else os.path.join(path, "model_final_f05665.pkl")
        # detectron2's DetectionCheckpointer -> fvcore Checkpointer.load:
        assert os.path.isfile(checkpoint), f"Checkpoint {checkpoint} not found!"
        CALLS["detector"] = dict(name=name, device=str(device), path=path)
