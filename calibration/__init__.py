"""Calibration procedures and the files they write.

Owns room registration, glasses-body and screen-corner calibration, and the shipped rig and
character files. Uses `rig` for geometry and `drivers` for live tracker data.
"""
