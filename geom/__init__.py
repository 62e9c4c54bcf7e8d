"""Small float kernels shared by the motion core and the rig (a leaf: stdlib and numpy only).

One module per concept: :mod:`.vec3` (3-vectors), :mod:`.mat3` (3x3 matrices), :mod:`.rotation`
(Rodrigues and rotation-matrix helpers), :mod:`.quat` (unit quaternions), :mod:`.smooth`
(smoothstep), :mod:`.fit` (Kabsch and plane fits, NumPy), :mod:`.fit_unrolled` (the same Kabsch fit
unrolled in plain floats for the per-frame head fit) and :mod:`.atomic` (files written whole or not
at all). Per-frame callers import the functions by name (``from vrfighter.geom.vec3 import cross``)
so a call costs no module attribute lookup.
"""
