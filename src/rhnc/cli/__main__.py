"""``python -m rhnc.cli``."""

import sys

from rhnc.cli.main import main

sys.exit(main())
