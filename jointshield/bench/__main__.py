"""``python -m jointshield.bench``: the joint-limit benchmark."""

from ..cli import run_tool
from .runner import main

raise SystemExit(run_tool(main, "python -m jointshield.bench"))
