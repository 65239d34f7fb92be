"""The registry of controllers: the built-in laws, and users' own through entry points.

A user's package adds a controller without editing this one by declaring, in its packaging
metadata, an entry point in the group ``platoon_ros.controllers`` that names a
:class:`~platoon_ros.model.controllers.base.Controller` subclass::

    [project.entry-points."platoon_ros.controllers"]
    fvdm = "my_package.fvdm:FVDM"

``model.type`` in a scenario names a registered controller (by its ``name``).
"""

from __future__ import annotations

from functools import lru_cache
from importlib.metadata import entry_points

from platoon_ros.errors import InputError
from platoon_ros.model.controllers.acc import ACC
from platoon_ros.model.controllers.base import Controller, Input, Observation, Param
from platoon_ros.model.controllers.cacc_path import CACCPath
from platoon_ros.model.controllers.cacc_ploeg import CACCPloeg
from platoon_ros.model.controllers.follower_stopper import FollowerStopper
from platoon_ros.model.controllers.fovm import FOVM
from platoon_ros.model.controllers.idm import IDM
from platoon_ros.model.controllers.ovm import OVM
from platoon_ros.model.controllers.povm import POVM
from platoon_ros.model.controllers.tovm import TOVM

GROUP = "platoon_ros.controllers"
# the paper's laws, then the ones the field compares against
BUILT_IN: tuple[type[Controller], ...] = (OVM, POVM, TOVM, FOVM, IDM, ACC, CACCPloeg, CACCPath, FollowerStopper)

__all__ = [
    "GROUP",
    "BUILT_IN",
    "Controller",
    "Input",
    "Observation",
    "Param",
    "ControllerError",
    "registry",
    "law_class",
    "is_registered",
    "get",
]
_BUILT_IN = {c.name: c for c in BUILT_IN}


class ControllerError(InputError):
    """A controller that cannot be loaded or is not registered."""


@lru_cache(maxsize=1)
def registry() -> dict[str, type[Controller]]:
    """Every registered controller by name: the built-ins first, then entry points."""
    out: dict[str, type[Controller]] = dict(_BUILT_IN)
    for ep in sorted(entry_points(group=GROUP), key=lambda e: e.name):
        if ep.value.startswith("platoon_ros.model.controllers."):
            continue  # our own, listed above
        try:
            cls = ep.load()
        except Exception as err:  # a broken plugin must not take the others down
            raise ControllerError(
                f"controller entry point {ep.name!r} ({ep.value}): cannot be loaded: {type(err).__name__}: {err}"
            ) from None
        if not (isinstance(cls, type) and issubclass(cls, Controller)) or not getattr(cls, "name", ""):
            raise ControllerError(
                f"controller entry point {ep.name!r} ({ep.value}): not a Controller subclass with a name"
            )
        if cls.name in out and out[cls.name] is not cls:
            raise ControllerError(f"controller entry point {ep.name!r}: the name {cls.name!r} is taken")
        out[cls.name] = cls
    return out


def law_class(name: str) -> type[Controller]:
    """The controller class registered as ``name``. A built-in is found without reading the entry
    points: that reads the metadata of every installed distribution (about 55 ms in a ROS venv),
    which every world and vehicle process would pay at start-up."""
    cls = _BUILT_IN.get(name)
    if cls is not None:
        return cls
    known = registry()
    if name not in known:
        raise ControllerError(f"model.type = {name!r}: must be one of {', '.join(known)}")
    return known[name]


def is_registered(name: str) -> bool:
    return name in _BUILT_IN or name in registry()


def get(name: str) -> Controller:
    """An instance of the controller registered as ``name``."""
    return law_class(name)()
