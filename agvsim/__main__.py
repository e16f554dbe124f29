"""``python -m agvsim``."""

import sys

from agvsim.cli import main

sys.exit(main())
