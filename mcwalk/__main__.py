"""``python -m mcwalk``: the command line."""

import sys

from mcwalk.sim.cli import main

sys.exit(main())
