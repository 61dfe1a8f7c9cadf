"""``python -m jointshield.viz``: the ``jointshield view`` command."""

from .view import view_main

raise SystemExit(view_main())
