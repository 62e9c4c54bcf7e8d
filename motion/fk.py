"""Forward kinematics, vectorised over frames.

One pass down the hierarchy; each step is a batched 3x3 product over all frames, so the cost is
``J`` NumPy calls whatever the number of frames.
"""

from __future__ import annotations

import numpy as np

from .model import Motion


def forward_kinematics(motion: Motion, *, metres: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """World positions and rotations of every joint on every frame.

    Takes a :class:`Motion`; returns ``(positions (F, J, 3), rotations (F, J, 3, 3))``, positions in
    metres (or the file's native units with ``metres=False``), Y up, in the capture's world frame.
    """
    parents = motion.skeleton.parents
    local_r = motion.rotations
    local_t = motion.translations
    f, j = local_t.shape[:2]
    world_r = np.empty_like(local_r)
    world_p = np.empty_like(local_t)
    world_r[:, 0] = local_r[:, 0]
    world_p[:, 0] = local_t[:, 0]
    for k in range(1, j):
        p = parents[k]
        parent_r = world_r[:, p]
        world_r[:, k] = parent_r @ local_r[:, k]
        world_p[:, k] = world_p[:, p] + np.einsum("fab,fb->fa", parent_r, local_t[:, k])
    if metres:
        world_p *= motion.skeleton.scale_to_m
    return world_p, world_r
