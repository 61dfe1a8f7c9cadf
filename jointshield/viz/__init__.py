"""Visualisation: self-contained HTML animations (meshcat) and figures (matplotlib).

:func:`export_html` writes one HTML file that replays one or more trajectories side by side
in meshcat's three.js viewer; it opens from ``file://`` without a server or a network.
:func:`plot` draws joint positions against their limits and bands, torques and energy.
:func:`view_main` is the ``jointshield view`` command line.

Colour coding of the HTML animation: every visual of a link driven by a limited joint is
drawn in its own colour while the joint is clear of its barrier band, turns **amber** while
the joint is inside its band (``margin < band``) and **red** once the joint is past its limit
(``margin < 0``). The state of each animation frame is the worst over the trajectory samples
that frame covers, so a brief crossing between two frames still shows.

Modules: :mod:`~jointshield.viz.html` (the export and its player, whose page, style and
script are the package data files ``player.html``, ``player.css`` and ``player.js``),
:mod:`~jointshield.viz.recorder` (the in-memory meshcat scene), :mod:`~jointshield.viz.plot`
(the figures; matplotlib is imported when a figure is drawn) and
:mod:`~jointshield.viz.view` (the command).
"""

from .colors import BAND_COLOR, LIMIT_COLOR
from .html import ExportResult, export_html
from .plot import plot
from .view import view_main

__all__ = ["BAND_COLOR", "ExportResult", "LIMIT_COLOR", "export_html", "plot", "view_main"]
