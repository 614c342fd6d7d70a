"""The scenario API under its earlier name: ``jaxposture.config`` is :mod:`jaxposture.scenarios`."""

from .scenarios import *  # noqa: F403
from .scenarios import __all__  # noqa: F401
