"""Bounded, total parsing of text nobody vouched for: files a command reads, YAML from the network.

Everything here either returns a value of bounded size or raises :class:`InputError` with
one line naming what was wrong, within a fraction of a second and without large memory:

- :func:`read_text`: a regular file only (a directory, FIFO, socket or device is refused
  before it is opened, so nothing blocks), at most ``max_bytes``, strict UTF-8;
- :func:`load_yaml`: safe YAML with at most ``max_depth`` levels of nesting and at most
  ``max_nodes`` nodes once every alias is expanded (so "billion laughs" is refused while it
  is still a few hundred bytes), and YAML 1.1 numbers such as ``1e9`` read as floats;
- :func:`show`: a value as it goes into an error message, cut to about 80 characters.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.resolver import Resolver

from platoon_ros.errors import SHOW_CHARS as SHOW_CHARS  # re-exported
from platoon_ros.errors import InputError
from platoon_ros.errors import show as show  # re-exported

MAX_FILE_BYTES = 1 << 20  # a scenario, a sweep file
# A run's metadata.yaml lists every topic the world records (about 350 bytes each): 1.05 MB at
# N = 1000 (scenario.MAX_VEHICLES, 2004 topics). Four times that, so a namespaced or SUMO run at
# the maximum still reads; MAX_NODES bounds the parse as well.
MAX_METADATA_BYTES = 4 << 20
MAX_DEPTH = 50
MAX_NODES = 200_000  # YAML nodes with every alias expanded
MAX_INT_CHARS = 64  # an integer literal (longer ones cost quadratic time, or fail in int())


def show_path(path: str | os.PathLike[str], limit: int = 2 * SHOW_CHARS) -> str:
    """A path for an error message: quoted, and if long cut at the front, so its file name stays."""
    text = repr(str(path))
    return text if len(text) <= limit else "'..." + text[-(limit - 4) :]


def read_text(path: str | os.PathLike[str], what: str = "file", max_bytes: int = MAX_FILE_BYTES) -> str:
    """The UTF-8 text of a regular file of at most ``max_bytes`` bytes, or :class:`InputError`."""
    name = f"{what} {show_path(path)}"
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(f"{name}: no such file") from None
    except OSError as err:
        raise InputError(f"{name}: cannot be read ({err.strerror or err})") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{name}: is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{name}: is not a regular file (a FIFO, socket or device)")
    if st.st_size > max_bytes:
        raise InputError(f"{name}: {st.st_size} bytes, over the limit of {max_bytes} bytes")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as err:
        raise InputError(f"{name}: cannot be read ({err.strerror or err})") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):  # replaced between stat and open
            raise InputError(f"{name}: is not a regular file")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(max_bytes + 1)
    except OSError as err:
        raise InputError(f"{name}: cannot be read ({err.strerror or err})") from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise InputError(f"{name}: over the limit of {max_bytes} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputError(f"{name}: not UTF-8 text (invalid byte at offset {err.start})") from None


# YAML 1.1 as people write it: 1e9, 1.0e9, 1.0e+308 and .5 are floats (PyYAML needs a dot
# and a signed exponent, so "1e9" would be the string '1e9').
_FLOAT = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


class _Limit(InputError):
    """A bound crossed while composing; :func:`load_yaml` names the document."""


if yaml.__with_libyaml__:
    from yaml._yaml import CParser

    class _Parsed(Composer, CParser, SafeConstructor, Resolver):
        """libyaml's scanner and parser (C: a 1 MB rosbag2 metadata.yaml in 0.5 s, not 2.3 s),
        PyYAML's own composer first in the MRO, so the bounds below still see every node."""

        def __init__(self, stream: str) -> None:
            CParser.__init__(self, stream)
            Composer.__init__(self)
            SafeConstructor.__init__(self)
            Resolver.__init__(self)

else:  # a PyYAML built without libyaml: the same, in Python
    _Parsed = yaml.SafeLoader  # type: ignore[misc,assignment]


class _BoundedLoader(_Parsed):
    """A safe loader that counts nesting and expanded size while it composes the node graph."""

    max_depth = MAX_DEPTH
    max_nodes = MAX_NODES

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._size: dict[int, int] = {}

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > self.max_depth:
                raise _Limit(f"nested deeper than {self.max_depth} levels")
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        size = self._size.get(id(node))
        if size is None:
            size = 1
            if isinstance(node, yaml.SequenceNode):
                size += sum(self._size.get(id(c), 1) for c in node.value)
            elif isinstance(node, yaml.MappingNode):
                size += sum(self._size.get(id(k), 1) + self._size.get(id(v), 1) for k, v in node.value)
            self._size[id(node)] = size
        if size > self.max_nodes:
            raise _Limit(f"more than {self.max_nodes} values once its aliases are expanded")
        return node

    def construct_yaml_int(self, node: Any) -> Any:
        if len(node.value) > MAX_INT_CHARS:
            raise _Limit(f"an integer of more than {MAX_INT_CHARS} characters at line {node.start_mark.line + 1}")
        return super().construct_yaml_int(node)


_BoundedLoader.add_constructor("tag:yaml.org,2002:int", _BoundedLoader.construct_yaml_int)  # type: ignore[type-var]
_BoundedLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def load_yaml(
    text: str,
    what: str = "YAML",
    *,
    max_bytes: int = MAX_FILE_BYTES,
    max_depth: int = MAX_DEPTH,
    max_nodes: int = MAX_NODES,
) -> Any:
    """One YAML document from ``text``, within the bounds, or :class:`InputError`."""
    if len(text) > max_bytes:
        raise InputError(f"{what}: {len(text)} characters, over the limit of {max_bytes}")
    if _flow_depth(text) > max_depth:  # before PyYAML, whose scanner is quadratic in flow depth
        raise InputError(f"{what}: nested deeper than {max_depth} levels")
    loader_cls = type("_Loader", (_BoundedLoader,), {"max_depth": max_depth, "max_nodes": max_nodes})
    loader = loader_cls(text)
    try:
        return loader.get_single_data()
    except _Limit as err:
        raise InputError(f"{what}: {err}") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(f"{what}: not valid YAML{where}") from None
    except RecursionError:  # defensive: the depth bound stops nesting long before this
        raise InputError(f"{what}: nested too deeply") from None
    finally:
        loader.dispose()


def _flow_depth(text: str) -> int:
    """Deepest nesting of [ and { (quotes not parsed: an over-count only refuses odd text)."""
    depth = deepest = 0
    for m in re.finditer(r"[\[\]{}]", text):
        depth += 1 if m.group() in "[{" else -1
        deepest = max(deepest, depth)
    return deepest


def load_yaml_file(
    path: str | os.PathLike[str],
    what: str = "file",
    *,
    max_bytes: int = MAX_FILE_BYTES,
    max_depth: int = MAX_DEPTH,
    max_nodes: int = MAX_NODES,
) -> Any:
    """:func:`read_text` then :func:`load_yaml`, errors naming the file."""
    text = read_text(path, what, max_bytes)
    return load_yaml(
        text, f"{what} {show_path(Path(path))}", max_bytes=max_bytes, max_depth=max_depth, max_nodes=max_nodes
    )
