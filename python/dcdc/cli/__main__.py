"""``python -m dcdc.cli COMMAND ...``, the same as ``python -m dcdc``."""

import sys

from . import main

if __name__ == "__main__":
    sys.exit(main())
