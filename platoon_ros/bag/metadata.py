"""What a bag holds: :func:`bag_info` (topics, counts, time range, completeness) and
:func:`run_status` (the writer's ``custom_data`` status and reason in metadata.yaml)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from platoon_ros.bag.scan import _Scan


@dataclass
class TopicInfo:
    name: str
    msgtype: str
    count: int


@dataclass
class BagInfo:
    """What ``platoon bag info`` prints. Counts are always of the messages read (CRCs checked);
    ``source`` is "summary" when they are the summary's (complete), else "stream" (counted up
    to the first unreadable byte)."""

    path: Path
    size: int
    topics: list[TopicInfo]
    start_ns: int
    end_ns: int
    complete: bool
    source: str
    problem: str = ""  # why it is not complete
    files: list[Path] = field(default_factory=list)  # every MCAP file, in order (several: a split bag)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics)

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns


def bag_info(path: str | Path) -> BagInfo:
    """Topics (with zero-message ones), types, counts and time range of a bag.

    Every record is read (CRCs checked), so ``complete`` is exactly ``read_run``'s: a file
    cut short or damaged is counted up to its first unreadable byte and ``complete`` is False.
    """
    scan = _Scan(path)
    for _ in scan.messages(data=False):
        pass
    topics = [TopicInfo(topic, msgtype, scan.counts[cid]) for cid, (topic, msgtype) in scan.channels.items()]
    return BagInfo(
        scan.file,
        scan.size,
        topics,
        scan.start or 0,
        scan.end or 0,
        scan.complete,
        "summary" if scan.complete else "stream",
        "" if scan.complete else scan.problem,
        scan.files,
    )


def run_status(path: str | Path) -> tuple[str, str]:
    """(``custom_data.status``, ``custom_data.reason``) from a bag directory's metadata.yaml.

    ("", "") for a bare .mcap file, a bag whose writer left no metadata.yaml (killed hard:
    the file is then incomplete too) or metadata without these keys (another recorder).
    """
    from platoon_ros.errors import PlatoonError
    from platoon_ros.untrusted import MAX_METADATA_BYTES, load_yaml_file

    meta = Path(path) / "metadata.yaml"
    if not meta.is_file():
        return "", ""
    try:
        info = load_yaml_file(meta, "metadata", max_bytes=MAX_METADATA_BYTES)["rosbag2_bagfile_information"]
        custom = info["custom_data"]
    except (PlatoonError, KeyError, TypeError):
        return "", ""
    if not isinstance(custom, dict):
        return "", ""
    return _one_line(custom.get("status")), _one_line(custom.get("reason"))


def _one_line(value) -> str:
    from platoon_ros.untrusted import show

    if value is None or value == "":
        return ""
    if not isinstance(value, str):
        return show(value, 300)
    line = value.splitlines()[0] if value.strip() else ""
    return line if len(line) <= 300 else line[:297] + "..."
