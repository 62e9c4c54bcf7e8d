"""The physical rig as data and geometry.

Owns rig files (screens, tracker-to-room transform, glasses marker body, eyes), the head target
computed from the five glasses markers, filtering and prediction, and the off-axis projection of
each eye onto each screen. Pure geometry on numpy/scipy; room frame is Y up, metres.
"""
