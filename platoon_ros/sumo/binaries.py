"""Where SUMO is, and its Python bindings imported without their import-time chatter."""

from __future__ import annotations

import contextlib
import io
import os
import shutil
from pathlib import Path
from types import ModuleType

from platoon_ros.errors import InputError
from platoon_ros.model.spec import Scenario


class SumoMissing(InputError):
    """SUMO (the eclipse-sumo package, or its binaries) is not installed."""


class NoDisplay(InputError):
    """``--sumo-gui`` where there is no display to open it on."""


def sumo_home() -> Path:
    """SUMO_HOME of the ``eclipse-sumo`` wheel, else of the environment variable."""
    try:
        import sumo  # the eclipse-sumo wheel

        return Path(sumo.SUMO_HOME)
    except ImportError:
        home = os.environ.get("SUMO_HOME")
        if not home:
            raise SumoMissing(
                "world.engine sumo: SUMO is not installed (pip install eclipse-sumo libsumo traci, or set SUMO_HOME)"
            ) from None
        return Path(home)


def binary(name: str) -> str:
    """The path of SUMO's program ``name`` (sumo, sumo-gui, netconvert); one line if it is missing."""
    found = sumo_home() / "bin" / name
    if found.is_file() and os.access(found, os.X_OK):
        return str(found)
    other = shutil.which(name)
    if other:
        return other
    raise SumoMissing(f"world.engine sumo: the SUMO program {name!r} is missing (looked in {found.parent} and PATH)")


def check_display() -> None:
    """``--sumo-gui`` needs a display: one line where there is none."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise NoDisplay("--sumo-gui: no display (DISPLAY is not set); run without --sumo-gui")


def api(gui: bool) -> ModuleType:
    """libsumo (in process), or traci when the GUI is wanted (libsumo has none)."""
    with contextlib.redirect_stdout(io.StringIO()):  # libsumo prints a pyarrow version warning
        try:
            if gui:
                import traci as mod
            else:
                import libsumo as mod
        except ImportError as err:
            raise SumoMissing(
                f"world.engine sumo: {err.name or 'libsumo'} is not installed (pip install libsumo traci)"
            ) from None
    return mod


def one_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return (text[0] if text else type(err).__name__)[:300]


def preflight(scenario: Scenario) -> None:
    """Before a run touches its ``--out``: the SUMO programs and bindings it will need are there."""
    w = scenario.world
    if w.engine != "sumo":
        return
    gui = w.gui
    if gui:
        check_display()
    binary("sumo-gui" if gui else "sumo")
    if scenario.road.ring:
        binary("netconvert")
    api(gui)
