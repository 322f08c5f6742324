"""Baselines the learned monitors are measured against in ``evaluate``.

- :mod:`.regressor`: a small CNN that predicts the steering command from one frame; its
  residual ``|u - f(x)|`` rivals CFAM.
- :mod:`.motion`: the camera's yaw between frames from phase correlation, fitted to the
  command on nominal drives; its residual rivals SFAM.

Both are calibrated and triggered exactly like the monitors
(:mod:`anomon_forensics.detection.calibrate`).
"""
