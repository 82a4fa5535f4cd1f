"""``python -m uavtrack.cli``: the ``uavtrack`` command."""

import sys

from uavtrack.cli import main

if __name__ == "__main__":
    sys.exit(main())
