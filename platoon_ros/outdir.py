"""Output directories (``--out``): checked before anything runs, and ``--force`` removes only what we wrote.

- :func:`prepare_bag_dir` (``run``, ``record``): DIR may hold a bag; ``--force`` removes
  exactly its ``metadata.yaml`` and the files that metadata names (``relative_file_paths``).
- :func:`prepare_tree` (``paper``, ``demo``): the command keeps a manifest,
  ``DIR/.platoon-manifest.json``, of every file and directory it wrote (:func:`write_manifest`);
  ``--force`` removes exactly the listed files that are still there, unchanged, then the
  listed directories.

Anything else in DIR (a file not listed, a symbolic link, a FIFO, a changed file) makes the
command refuse with one line naming it, and nothing is removed: every entry is checked
before the first removal. A symbolic link given as DIR is refused, never followed.
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
from pathlib import Path, PurePosixPath
from typing import NoReturn

from platoon_ros.errors import InputError
from platoon_ros.untrusted import MAX_METADATA_BYTES, load_yaml_file, read_text, show, show_path

MANIFEST = ".platoon-manifest.json"
METADATA = "metadata.yaml"
MAX_ENTRIES = 100_000  # entries looked at in DIR before it is refused as not ours
MAX_DEPTH = 16


class OutDirError(InputError):
    """``--out`` cannot be used as it is; nothing was removed."""


def _refuse(out: str | os.PathLike, message: str, flag: str = "--out") -> NoReturn:
    raise OutDirError(f"{flag} {show_path(out)}: {message}")


def check_target(out: str | os.PathLike, flag: str = "--out") -> Path:
    """DIR as a path: absent, or a real directory (a symbolic link or a file is refused)."""
    path = Path(out)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return path
    except OSError as err:
        _refuse(out, f"cannot be examined ({err.strerror})", flag)
    if stat.S_ISLNK(st.st_mode):
        _refuse(out, "is a symbolic link (give the directory itself; links are never followed)", flag)
    if not stat.S_ISDIR(st.st_mode):
        _refuse(out, "exists and is not a directory", flag)
    return path


def make_writable(path: Path, out: str | os.PathLike, flag: str = "--out") -> None:
    """Create DIR (and its parents) and prove it writable with a probe file, which is removed."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        _refuse(out, "cannot be created: a part of the path is a file, not a directory", flag)
    except OSError as err:
        _refuse(out, f"cannot be created ({err.strerror})", flag)
    try:
        fd, probe = tempfile.mkstemp(prefix=".platoon-write-probe-", dir=path)
    except OSError as err:
        _refuse(out, f"is not writable ({err.strerror})", flag)
    os.close(fd)
    os.unlink(probe)


def _entries(path: Path, out, flag: str) -> list[tuple[str, os.stat_result]]:
    """Every entry under DIR as (relative posix path, lstat), directories before their contents."""
    found: list[tuple[str, os.stat_result]] = []

    def walk(directory: Path, rel: PurePosixPath, depth: int) -> None:
        try:
            with os.scandir(directory) as it:
                names = sorted(e.name for e in it)
        except OSError as err:
            _refuse(out, f"{show(str(rel) or '.')} cannot be listed ({err.strerror}); nothing was removed", flag)
        for name in names:
            if len(found) >= MAX_ENTRIES:
                _refuse(
                    out, f"holds more than {MAX_ENTRIES} entries: not an output of this tool; nothing was removed", flag
                )
            try:
                st = os.lstat(directory / name)
            except OSError as err:  # removed or replaced while we looked
                _refuse(out, f"{show(str(rel / name))} cannot be examined ({err.strerror}); nothing was removed", flag)
            found.append((str(rel / name), st))
            if stat.S_ISDIR(st.st_mode):
                if depth >= MAX_DEPTH:
                    _refuse(
                        out,
                        f"{show(str(rel / name))}: nested deeper than {MAX_DEPTH} levels: not an output "
                        f"of this tool; nothing was removed",
                        flag,
                    )
                walk(directory / name, rel / name, depth + 1)

    walk(path, PurePosixPath(), 0)
    return found


def _kind(st: os.stat_result) -> str:
    if stat.S_ISLNK(st.st_mode):
        return "a symbolic link"
    if stat.S_ISDIR(st.st_mode):
        return "a directory"
    return "a regular file" if stat.S_ISREG(st.st_mode) else "a FIFO, socket or device"


def _not_ours(out, rel: str, why: str, flag: str) -> NoReturn:
    _refuse(out, f"{show(rel)} {why}, so --force removes nothing", flag)


def _remove(path: Path, files: list[str], dirs: list[str]) -> None:
    for rel in files:
        os.unlink(path / rel)
    for rel in sorted(dirs, key=lambda d: -d.count("/")):  # deepest first
        os.rmdir(path / rel)


# --- bag directories (run, record) ---------------------------------------------------------


def prepare_bag_dir(out: str | os.PathLike, force: bool, flag: str = "--out") -> Path:
    """DIR ready for a new bag: absent or empty, or (``force``) holding only a bag's files, removed."""
    path = check_target(out, flag)
    if path.is_dir():
        entries = _entries(path, out, flag)
        if entries:
            if not force:
                _refuse(out, "directory is not empty (use --force to replace a bag this tool wrote)", flag)
            _remove(path, _bag_files(path, entries, out, flag), [])
    make_writable(path, out, flag)
    return path


def _bag_files(path: Path, entries, out, flag: str) -> list[str]:
    kinds = dict(entries)
    meta = kinds.get(METADATA)
    if meta is None:
        _not_ours(out, entries[0][0], f"is not part of a bag (no {METADATA} lists it)", flag)
    if not stat.S_ISREG(meta.st_mode):
        _not_ours(out, METADATA, f"is {_kind(meta)}", flag)
    try:
        info = load_yaml_file(path / METADATA, METADATA, max_bytes=MAX_METADATA_BYTES)["rosbag2_bagfile_information"]
        named = info["relative_file_paths"]
        if not isinstance(named, list) or not all(isinstance(n, str) for n in named):
            raise TypeError
    except InputError as err:
        _refuse(out, f"{err}, so --force removes nothing", flag)
    except (TypeError, KeyError, IndexError):
        _not_ours(out, METADATA, "is not rosbag2 metadata", flag)
    ours = {METADATA, *named}
    for rel, st in entries:
        if not stat.S_ISREG(st.st_mode):
            _not_ours(out, rel, f"is {_kind(st)}", flag)
        if rel not in ours:
            _not_ours(out, rel, f"is not named by {METADATA}", flag)
    return [rel for rel, _st in entries if rel != METADATA] + [METADATA]


# --- trees with a manifest (paper, demo) -----------------------------------------------------


def prepare_tree(out: str | os.PathLike, force: bool, command: str, flag: str = "--out") -> Path:
    """DIR ready for ``platoon COMMAND``: absent or empty, or (``force``) holding only what the
    manifest of an earlier ``platoon COMMAND`` lists, which is removed."""
    path = check_target(out, flag)
    if path.is_dir():
        entries = _entries(path, out, flag)
        if entries:
            if not force:
                _refuse(
                    out, f"directory is not empty (use --force to replace an earlier 'platoon {command}' output)", flag
                )
            files, dirs = _tree_files(path, entries, out, command, flag)
            _remove(path, files, dirs)
            os.unlink(path / MANIFEST)
    make_writable(path, out, flag)
    return path


def _tree_files(path: Path, entries, out, command: str, flag: str) -> tuple[list[str], list[str]]:
    kinds = dict(entries)
    st = kinds.get(MANIFEST)
    if st is None:
        _not_ours(out, entries[0][0], f"is not listed by a {MANIFEST} of 'platoon {command}'", flag)
    if not stat.S_ISREG(st.st_mode):
        _not_ours(out, MANIFEST, f"is {_kind(st)}", flag)
    files, dirs = _read_manifest(path, out, command, flag)
    present, present_dirs = [], []
    for rel, st in entries:
        if rel == MANIFEST:
            continue
        if stat.S_ISDIR(st.st_mode) and rel in dirs:
            present_dirs.append(rel)
        elif stat.S_ISREG(st.st_mode) and rel in files:
            if (st.st_size, st.st_mtime_ns) != files[rel]:
                _not_ours(out, rel, f"was changed after 'platoon {command}' wrote it", flag)
            present.append(rel)
        elif not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)) or rel in files or rel in dirs:
            _not_ours(out, rel, f"is {_kind(st)}", flag)
        else:
            _not_ours(out, rel, f"is not listed in {MANIFEST}", flag)
    return present, present_dirs


def _read_manifest(path: Path, out, command: str, flag: str) -> tuple[dict[str, tuple[int, int]], set[str]]:
    try:
        data = json.loads(read_text(path / MANIFEST, MANIFEST))
        if data.get("command") != command:
            _not_ours(out, MANIFEST, f"is not from 'platoon {command}' (it names {show(data.get('command'))})", flag)
        files = {_rel(f["path"]): (int(f["size"]), int(f["mtime_ns"])) for f in data["files"]}
        dirs = {_rel(d) for d in data["dirs"]}
    except InputError as err:
        if isinstance(err, OutDirError):
            raise
        _refuse(out, f"{err}, so --force removes nothing", flag)
    except (ValueError, TypeError, KeyError, AttributeError, RecursionError):
        _not_ours(out, MANIFEST, "is damaged", flag)
    return files, dirs


def _rel(text: object) -> str:
    """A manifest path: relative, normalised, inside DIR."""
    if not isinstance(text, str) or not text or text.startswith("/"):
        raise ValueError(text)
    parts = PurePosixPath(text).parts
    if any(p in ("..", ".") for p in parts) or str(PurePosixPath(*parts)) != text:
        raise ValueError(text)
    return text


def write_manifest(path: Path, command: str) -> Path:
    """Record every regular file and directory now under DIR (which the command found empty)."""
    files, dirs = [], []
    for rel, st in _entries(path, path, "--out"):
        if rel in (MANIFEST, MANIFEST + ".tmp"):
            continue
        if stat.S_ISDIR(st.st_mode):
            dirs.append(rel)
        elif stat.S_ISREG(st.st_mode):
            files.append({"path": rel, "size": st.st_size, "mtime_ns": st.st_mtime_ns})
    tmp = path / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps({"command": command, "files": files, "dirs": dirs}, indent=1) + "\n")
    tmp.replace(path / MANIFEST)
    return path / MANIFEST
