"""Optional GPU backends for the calibration stage (SegMAN, SAM 3D Objects).

Each runs in its own Python environment (their torch/mmcv pins cannot live in the worker's):
``runner`` starts ``child.py`` with that environment's interpreter and trades frames for masks
or point maps over a pipe. They check their files and environment when built and raise
``worker.pipeline.errors.BackendUnavailableError`` with what is missing; the CPU defaults
(``wood`` segmenter, ``pointmap`` box geometry) need neither. They are registered by name with
the built-ins: ``segman`` in ``masks``, ``sam3d_objects`` in ``pointmap``. ``bbt doctor
--backend NAME`` loads one and runs a frame (README, "GPU backends").
"""
