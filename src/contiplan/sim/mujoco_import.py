"""The optional ``mujoco`` package (extra ``sim``): importing it, or saying how to install it.

Every part of :mod:`contiplan.sim` that runs MuJoCo asks :func:`require_mujoco` for the module,
so that a missing package is one :class:`MujocoMissing` error with the install hint.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from contiplan.errors import ContiplanError

MISSING_MUJOCO = "simulate needs the optional 'mujoco' package: pip install 'contiplan[sim]'"


class MujocoMissing(ContiplanError):
    """The optional ``mujoco`` package is not installed."""

    def __init__(self) -> None:
        super().__init__(MISSING_MUJOCO)


def require_mujoco() -> ModuleType:
    """The ``mujoco`` module; raises :class:`MujocoMissing` when it cannot be imported."""
    try:
        return importlib.import_module("mujoco")
    except ImportError:
        raise MujocoMissing() from None
