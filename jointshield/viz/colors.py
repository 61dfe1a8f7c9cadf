"""The colours of the colour coding, shared by the HTML player and the figures."""

__all__ = ["BAND_COLOR", "LIMIT_COLOR"]

#: RGB [0-1] of a link whose joint is inside its barrier band.
BAND_COLOR = (1.0, 0.62, 0.0)
#: RGB [0-1] of a link whose joint is past its limit.
LIMIT_COLOR = (0.9, 0.08, 0.08)
