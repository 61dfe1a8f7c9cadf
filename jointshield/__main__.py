"""``python -m jointshield``: the command line."""

from .cli import main

raise SystemExit(main())
