"""``python -m exo_pneumatic <exe> [args]``: the same dispatcher as ``exo-pneumatic``."""

import sys

from exo_pneumatic.cli import main

sys.exit(main())
