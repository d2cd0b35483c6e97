"""``python -m hilnav`` is the ``hilnav`` command."""

import sys

from hilnav.cli import main

sys.exit(main())
