"""``python -m gridnav ...``: the same as the ``gridnav`` command."""

import sys

from .cli import main

sys.exit(main())
