"""``python -m jointshield.bench``: the joint-limit benchmark."""

from .runner import main

raise SystemExit(main())
