"""What the parts of ``WorldNode`` share: its attributes and the methods one part calls on another.

``WorldNode`` is assembled from mixins (``intake``, ``disturb``, ``liveness``, ``graph``,
``collect``, ``reporting``), each of which uses state that ``WorldNode.__init__`` sets up.
``WorldState`` declares that state with its types, so each mixin is type-checked on its own.
Annotations only: nothing here is assigned, so no declaration can shadow a real method or value.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from platoon_ros.model.disturbances import DisturbancePlan
from platoon_ros.model.platoon import Platoon
from platoon_ros.model.spec import Scenario
from platoon_ros.ros.runtime import StopFlag, Waiter
from platoon_ros.ros.world.recording import StepRecorder


class WorldState:
    # the run
    node: Any  # rclpy.node.Node (no type information)
    s: Scenario
    p: Platoon
    n: int
    steps: int
    dt_ns: int
    stop: StopFlag
    time_mode: str
    step_timeout: float
    policy: str
    brake: float
    dist: DisturbancePlan
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    cmd: np.ndarray
    last_cmd: np.ndarray
    below: np.ndarray
    listeners: dict[int, int]
    t_start: float
    # the graph
    pub_states: Any
    pub_events: Any
    pub_scenario: Any
    pub_ego: list[Any]
    pub_pos: list[Any]
    sub_cmd: list[Any]
    sub_disturb: Any
    sub_vevents: Any
    cmd_route: dict[Any, int]
    waiter: Waiter
    cmd_topics: list[str]
    pos_topics: list[str]
    ego_topics: list[str]
    # resolved names (the node's namespace)
    states_topic: str
    scenario_topic: str
    events_topic: str
    disturb_topic: str
    vevents_topic: str
    clock: bool
    sumo: Any  # sumo_world.Sumo | None (world.engine sumo)
    # command latency (latency.CommandLatency): when each ego state of the step went out
    latency: Any
    ego_sent: list[float]
    step_sent: np.ndarray
    observers: int
    graph_timeout: float
    # the bag
    bag: StepRecorder | None
    bag_dir: str
    # counts and events
    held_commands: int
    late_commands: int
    ignored_commands: int
    vehicle_events: int
    states_published: int
    step_done: int
    events: list[tuple[int, str, int, int]]
    queued_disturbances: list[tuple[bytes, bytes]]
    _got: int
    # liveness and identity
    dead: list[bool]
    finished: set[int]
    rejoining: dict[int, int]
    rejoin_step: int
    supervised: bool
    restart_due: set[int]
    pids: dict[int, int]
    pidfds: dict[int, int]
    pids_file: str
    stop_reason_file: str  # where the launcher writes why it stops the run ("" without a launcher)
    remote: dict[int, tuple[str, int]]  # vehicle id -> (host, pid) of a vehicle placed with --hosts
    host_client: Any  # world.remote.HostClient, while a kill_vehicle fault of a remote vehicle is planned
    kills: dict[int, list[int]]
    pids_mtime: float
    cmd_gid: list[bytes | None]
    event_vehicle: dict[bytes, int]
    rogue_reported: set[bytes]
    budgets: dict[str, Any]  # input -> ros.intake.Budget (intake)
    vehicle_index: dict[str, int]
    vehicle_names: dict[int, str]
    # what one part calls on another (defined in the part named)
    event: Callable[..., None]  # reporting
    _refused: Callable[..., None]  # intake
    _take: Callable[..., None]  # intake
    _within_budget: Callable[..., Any]  # intake
    bind_events: Callable[..., bool]  # intake
    event_publishers: Callable[[], list[tuple[bytes, str]]]  # intake
    _take_disturbances: Callable[[int], None]  # disturb
    _idle: Callable[[int], None]  # graph
    bind_commands: Callable[..., bool]  # liveness
    mark_dead: Callable[[int, int, str, str], None]  # liveness
    exited: Callable[[], list[int]]  # liveness
    on_step_timeout: Callable[[int, list[int]], None]  # liveness
    read_pids: Callable[[], bool]  # liveness
    await_verdict: Callable[[], float]  # liveness
