"""``python -m uavtrack.pretrained NAME RUN_DIR``: make shipped policy NAME from a run."""

import sys

from uavtrack.pretrained.shipping import main

sys.exit(main())
