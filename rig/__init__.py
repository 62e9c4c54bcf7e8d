"""The physical rig as data and geometry (numpy/scipy only; no sockets, threads or clocks).

- :mod:`vrfighter.rig.rigfile`: TOML rig files -> validated frozen dataclasses (:class:`~vrfighter.rig.rigfile.Rig`):
  tracker, glasses, head filter settings, display, screens, fighter, supervisor keys, log, devices;
  every error names its field. Also the writer (commented TOML, atomic, with a backup).
- :mod:`vrfighter.rig.head`: tracker frames -> :class:`~vrfighter.rig.head.HeadState` (head target = centroid of the
  glasses' markers under the fitted pose, eyes, status tracked/coasting/lost), from the ``6d``
  body or raw ``3d`` markers (identified by their distance signature, Kabsch fit).
- :mod:`vrfighter.rig.filters`: One Euro filters for a point and an orientation; constant-velocity prediction.
- :mod:`vrfighter.rig.projection`: generalized off-axis projection per eye and screen (view and projection
  matrices; column vectors, OpenGL clip space, row-major numpy arrays).
- :mod:`vrfighter.rig.geometry`: rigid transforms, Kabsch, planes, float quaternion kernels.

Room frame: Y up, metres, origin on the floor at the middle of the main wall's bottom edge.
"""
