"""``python -m jointshield.viz``: the ``jointshield view`` command."""

import sys

from .view import view_main

sys.exit(view_main())
