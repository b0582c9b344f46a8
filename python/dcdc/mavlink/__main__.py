"""``python -m dcdc.mavlink``: the same as the ``dcdc-mavlink`` command."""

import sys

from .cli import main

sys.exit(main())
