"""``python -m vrfighter ...``: the same program as the ``vrfighter`` command."""

import sys

from vrfighter.runtime.cli import main

if __name__ == "__main__":
    sys.exit(main())
