"""ROS 2 message definitions (ros2msg text, with every dependency) for MCAP schemas.

Definitions are read from the ``share/<pkg>/msg/*.msg`` files of the ROS prefixes
(the venv, then ``AMENT_PREFIX_PATH``); ``platoon_msgs`` is read first from this repository's
``msg_schemas/msg`` when it is there: the hand codec writes that layout, so a bag's schema is
the one its bytes follow even when an older build of the interface package is installed (and a
bag can be written before the package is built).
"""

from __future__ import annotations

import functools
import os
import re
import sys
from pathlib import Path

from platoon_ros.errors import PlatoonError

PRIMITIVES = {
    "bool",
    "byte",
    "char",
    "float32",
    "float64",
    "int8",
    "uint8",
    "int16",
    "uint16",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "string",
    "wstring",
}
_SEPARATOR = "=" * 80

_REPO_MSGS = Path(__file__).resolve().parent.parent / "msg_schemas" / "msg"


class MessageDefinitionError(PlatoonError):
    """A message type's .msg file could not be found (an installation without it)."""


def _prefixes() -> list[Path]:
    out = [Path(sys.prefix)]
    out += [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return out


@functools.cache
def msg_text(msgtype: str) -> str:
    """The raw .msg text of ``pkg/msg/Name``."""
    pkg, _, name = msgtype.split("/")
    if pkg == "platoon_msgs" and (_REPO_MSGS / f"{name}.msg").is_file():
        return (_REPO_MSGS / f"{name}.msg").read_text()
    for prefix in _prefixes():
        f = prefix / "share" / pkg / "msg" / f"{name}.msg"
        if f.is_file():
            return f.read_text()
    raise MessageDefinitionError(f"no definition found for {msgtype} (is the ROS environment installed?)")


def _dependencies(msgtype: str) -> list[str]:
    pkg = msgtype.split("/")[0]
    deps = []
    for line in msg_text(msgtype).splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        ftype = re.sub(r"(\[.*\]|<=\d+)$", "", line.split()[0])
        ftype = re.sub(r"<=\d+$", "", ftype)
        if "=" in line.split(None, 1)[-1] and ftype in PRIMITIVES:
            continue  # a constant
        if ftype in PRIMITIVES:
            continue
        if ftype == "Header":
            full = "std_msgs/msg/Header"
        elif "/" in ftype:
            p, n = ftype.split("/")[0], ftype.split("/")[-1]
            full = f"{p}/msg/{n}"
        else:
            full = f"{pkg}/msg/{ftype}"
        if full not in deps:
            deps.append(full)
    return deps


@functools.cache
def message_definition(msgtype: str) -> str:
    """The ros2msg schema text: the type's own definition, then each dependency once."""
    seen: list[str] = []

    def visit(t: str) -> None:
        for d in _dependencies(t):
            if d not in seen:
                seen.append(d)
                visit(d)

    visit(msgtype)
    parts = [msg_text(msgtype).rstrip("\n")]
    for d in seen:
        pkg, _, name = d.split("/")
        parts.append(f"{_SEPARATOR}\nMSG: {pkg}/{name}\n{msg_text(d).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"
