"""rosbag2 bags: a directory with ``metadata.yaml`` (format version 9) and one MCAP file (several
for a split bag, ``platoon_ros.bag_split``).

The package by job: ``writer`` (:class:`BagWriter`: CDR messages as they are, in chunks), ``scan``
(a bag's files and the one checked pass over them: :data:`iter_raw`), ``reader`` (:func:`read_run`:
a run back into arrays; :func:`read_topic`, :func:`read_broadcasts`), ``engine_run``
(:func:`write_run`: an in-process run as the ROS runtime records it), ``metadata``
(:func:`bag_info`, :func:`run_status`), ``topics`` and ``errors``. Every public name is here.
"""

from __future__ import annotations

from platoon_ros.bag.engine_run import write_run
from platoon_ros.bag.errors import BagError, BagWriteFailed
from platoon_ros.bag.metadata import BagInfo, TopicInfo, bag_info, run_status
from platoon_ros.bag.reader import (
    BROADCAST_FIELDS,
    RecordedRun,
    _decode_event,
    _decode_string,
    read_broadcasts,
    read_run,
    read_topic,
)
from platoon_ros.bag.scan import MAX_BAG_FILES, is_complete, iter_raw, mcap_file, mcap_files
from platoon_ros.bag.topics import (
    ACCELERATION_COMMAND,
    CLOCK,
    CLOCK_TOPIC,
    EVENTS_TOPIC,
    PLATOON_STATE,
    SCENARIO_TOPIC,
    STATES_TOPIC,
    STRING,
    VEHICLE_STATE,
    WORLD_EVENT,
)
from platoon_ros.bag.writer import CHUNK_NS, TRANSIENT_LOCAL, BagWriter, Qos

__all__ = [
    "ACCELERATION_COMMAND",
    "BROADCAST_FIELDS",
    "CHUNK_NS",
    "CLOCK",
    "CLOCK_TOPIC",
    "EVENTS_TOPIC",
    "MAX_BAG_FILES",
    "PLATOON_STATE",
    "SCENARIO_TOPIC",
    "STATES_TOPIC",
    "STRING",
    "TRANSIENT_LOCAL",
    "VEHICLE_STATE",
    "WORLD_EVENT",
    "BagError",
    "BagInfo",
    "BagWriteFailed",
    "BagWriter",
    "Qos",
    "RecordedRun",
    "TopicInfo",
    "_decode_event",
    "_decode_string",
    "bag_info",
    "is_complete",
    "iter_raw",
    "mcap_file",
    "mcap_files",
    "read_broadcasts",
    "read_run",
    "read_topic",
    "run_status",
    "write_run",
]
