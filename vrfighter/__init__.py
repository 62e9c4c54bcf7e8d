"""vrfighter: a VR rig in which a morphology-independent kung-fu fighter strikes at a tracked head.

The repository's top-level folders are this package's subpackages (``rig/`` is
:mod:`vrfighter.rig`, ``motion/`` is :mod:`vrfighter.motion`, ...; see ``pyproject.toml``'s
``package-dir``). Importing this package imports nothing else: the command line starts fast.
"""

__version__ = "0.2.0"
