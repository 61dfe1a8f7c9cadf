"""The shield: a nominal torque in, the torque of the complete Riemannian system out.

:class:`Shield` is the public entry point; its parts are the modules of this package.
"""

from .parameters import ShieldParameters
from .shield import Controller, Shield, ShieldedController

__all__ = ["Controller", "Shield", "ShieldParameters", "ShieldedController"]
