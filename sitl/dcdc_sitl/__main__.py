"""``python -m dcdc_sitl``: the same as the ``dcdc-sitl`` command."""

import sys

from .cli import main

sys.exit(main())
