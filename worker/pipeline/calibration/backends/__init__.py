"""Optional GPU backends for the calibration stage (SegMAN, SAM 3D Objects).

They load their packages and weights only when built, and raise
``worker.pipeline.errors.BackendUnavailableError`` with what is missing otherwise; the CPU
defaults (``wood`` segmenter, ``pointmap`` box geometry) need neither. They are registered by
name with the built-ins: ``segman`` in ``masks``, ``sam3d_objects`` in ``pointmap``.
"""
