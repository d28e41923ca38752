"""``python -m magic_mirror_addon COMMAND ...`` (see ``cli.py``)."""

import sys

from .cli import main

sys.exit(main())
