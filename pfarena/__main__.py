"""``python -m pfarena`` is the ``pfarena`` command."""

import sys

from .cli import main

sys.exit(main())
