"""Where the shipped character library lives (``vrfighter.motion.characters.load_characters`` reads it).

``motion/`` cannot import ``calibration/``, so the motion core takes a path and the shells
(``runtime/``) pass :data:`CHARACTERS_FILE` unless the user gives another file.
"""

from __future__ import annotations

from pathlib import Path

CHARACTERS_FILE = Path(__file__).with_name("characters.toml")
"""The shipped character library (TOML, schema in :mod:`vrfighter.motion.characters`)."""
