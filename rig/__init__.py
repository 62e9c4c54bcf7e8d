"""The physical rig as data and geometry (numpy/scipy only; no sockets, threads or clocks).

- :mod:`vrfighter.rig.rigfile`: the public front of TOML rig files (``load_rig``, ``save_rig``, the shipped rigs);
  one module per job behind it: :mod:`vrfighter.rig.model` (frozen dataclasses: tracker, glasses, head
  filter settings, display, screens, fighter, supervisor keys, log, devices), :mod:`vrfighter.rig.validate`
  (text -> model, every error names its field; :mod:`vrfighter.rig.fields` holds those errors and the
  typed-field reader), :mod:`vrfighter.rig.writer` (commented TOML, atomic, with a backup).
- :mod:`vrfighter.rig.head`: tracker frames -> :class:`~vrfighter.rig.head.HeadState` (head target = centroid of the
  glasses' markers under the fitted pose, eyes, status tracked/coasting/lost), from the ``6d``
  body or raw ``3d`` markers (identified by their distance signature, Kabsch fit).
- :mod:`vrfighter.rig.filters`: One Euro filters for a point and an orientation; constant-velocity prediction.
- :mod:`vrfighter.rig.projection`: generalized off-axis projection per eye and screen (view and projection
  matrices; column vectors, OpenGL clip space, row-major numpy arrays).
- :mod:`vrfighter.rig.geometry`: rigid transforms (the kernels: Kabsch, planes, quaternions are in :mod:`vrfighter.geom`).

Room frame: Y up, metres, origin on the floor at the middle of the main wall's bottom edge.
"""
