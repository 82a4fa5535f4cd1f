"""``python -m uavtrack.pretrained NAME RUN_DIR``: make shipped policy NAME from a run."""

import sys

from uavtrack.policies.shipping import main

sys.exit(main())
