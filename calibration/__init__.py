"""Calibration procedures and the shipped rig files (``calibration/rigs/*.toml``).

- :mod:`vrfighter.calibration.room`: known room points measured by the tracker -> ``tracker.to_room``
  (Kabsch), residual per point; unlabelled markers matched to the points, symmetry detected.
- :mod:`vrfighter.calibration.glasses`: frames of the glasses held still -> the marker layout (origin at the
  centroid), rigidity check, the glasses frame in the 6d body frame.
- :mod:`vrfighter.calibration.screens`: four touched corners -> the screen rectangle, planarity and
  right-angle residuals.
- :mod:`vrfighter.calibration.measure`: pointer tracks, still periods and marker clouds out of tracker frames.
- :mod:`vrfighter.calibration.procedures`: measurement files, putting results into a rig, writing the rig
  file atomically with a backup, refusing results over the thresholds unless forced.

The command line is ``vrfighter calibrate room|glasses|screens`` (``runtime/cli/cmd_calibrate.py``).
Uses :mod:`rig` for geometry and :mod:`drivers` for tracker data.
"""
