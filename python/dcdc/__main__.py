"""``python -m dcdc COMMAND ...``: the ``dcdc`` command, for a Python whose
console scripts are not on PATH (a venv that is not activated, a pyenv
interpreter called by its path)."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
