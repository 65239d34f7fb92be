"""``world_node``'s program: ``main`` (parameters: ``parameters``), which builds a :class:`WorldNode` for the
scenario, runs it and writes the run summary (``summary_file``) however the run ends.

Exit statuses are ``outcome``'s: 0 ok, 1 failed, 2 bad input, 3 finished with faults, 130 interrupted.
"""

from __future__ import annotations

import faulthandler
import sys
from pathlib import Path

from platoon_ros import bag as bagio
from platoon_ros import jsonout
from platoon_ros.ros.interface import FAULT
from platoon_ros.ros.runtime import ServiceThread, StopFlag, bounded_teardown, init_rclpy, set_scheduling, sim_time
from platoon_ros.ros.world import sumo_world
from platoon_ros.ros.world.node import WorldNode
from platoon_ros.ros.world.outcome import (
    EXIT_FAILED,
    EXIT_FAULTS,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    Interrupted,
    RunFailed,
)
from platoon_ros.ros.world.parameters import PARAMETERS, RANGES, declare_parameters, follow_parameters  # noqa: F401


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.node import Node

    from platoon_ros.errors import InputError, PlatoonError
    from platoon_ros.scenario import TIME_MODES, ScenarioError, load_scenario

    argv = sys.argv if argv is None else argv
    faulthandler.enable()  # a crash in rclpy or Fast DDS leaves every thread's Python stack on stderr
    stop = StopFlag().install()
    if not set_scheduling("world_node") or not init_rclpy(argv, "world_node"):
        return EXIT_USAGE
    node = None
    world = None
    services = None
    summary_file = ""
    prm: dict = {}
    status, reason, code = "ok", "", EXIT_OK
    try:
        node = Node("world")
        prm = declare_parameters(node)
        summary_file = prm["summary_file"]
        if not prm["scenario_file"]:
            raise ScenarioError("parameter scenario_file: required (-p scenario_file:=FILE.yaml)")
        scenario = load_scenario(prm["scenario_file"])
        time_mode = prm["time_mode"] or scenario.simulation.time_mode
        if time_mode not in TIME_MODES:
            raise ScenarioError(f"parameter time_mode = {time_mode!r}: must be one of {', '.join(TIME_MODES)}")
        refused = sim_time(node, time_mode)
        if refused:
            raise ScenarioError(refused)
        if not prm["step_timeout"] > 0:
            raise ScenarioError(f"parameter step_timeout = {prm['step_timeout']!r}: must be > 0")
        compression = None if prm["compression"] in ("", "none") else prm["compression"]
        world = WorldNode(node, scenario, time_mode, float(prm["step_timeout"]), stop, bool(prm["publish_clock"]))
        follow_parameters(node, world)
        world.pids_file = prm["pids_file"]
        world.stop_reason_file = prm["stop_reason_file"]
        world.supervised = bool(prm["supervised"])
        world.graph_timeout = float(prm["graph_timeout"])
        if prm["observers"] < 0:
            raise ScenarioError(f"parameter observers = {prm['observers']}: must be >= 0")
        world.observers = int(prm["observers"])
        services = ServiceThread(node.context, [node]).start()
        world.publish_scenario()
        if prm["bag_dir"]:
            world.open_bag(prm["bag_dir"], compression)
        world.wait_graph(float(prm["graph_timeout"]))
        if prm["progress"]:
            print(
                f"[world] graph complete: {world.n} vehicles matched"
                + (
                    f"; waiting for {world.observers} observer(s) on /world/states and /world/scenario"
                    if world.observers
                    else ""
                )
                + (f"; holding {prm['start_hold']:g} s before step 0" if prm["start_hold"] > 0 else ""),
                file=sys.stderr,
                flush=True,
            )
        world.wait_observers(float(prm["graph_timeout"]))
        if prm["start_hold"] > 0:
            world.hold(float(prm["start_hold"]))
        world.run(bool(prm["progress"]))
        world.finish_events()
        world.flush_observers()
        if world._counts(FAULT):
            status, reason, code = (
                "faults",
                "finished with faults: "
                + ", ".join(f"{kind} x{count}" for kind, count in world._counts(FAULT).items()),
                EXIT_FAULTS,
            )
    except bagio.BagWriteFailed as err:  # a full disk: the complete chunks stay readable
        status, reason, code = "failed", world._bag_failure(str(err)) if world else str(err), EXIT_FAILED
    except InputError as err:  # a scenario, a parameter, a bag: one line, exit 2
        status, reason, code = "error", str(err), EXIT_USAGE
    except ParameterException as err:
        status, reason, code = "error", f"bad parameter: {str(err).splitlines()[0]}", EXIT_USAGE
    except RunFailed as err:
        status, reason, code = "failed", str(err), EXIT_FAILED
    except Interrupted:
        done = world.step_done if world is not None else -1
        why = _stop_reason(prm.get("stop_reason_file", "") if prm else "")
        if why:  # the launcher stopped the run because a process of it failed
            status, reason, code = "failed", why, EXIT_FAILED
        else:
            status, reason, code = "interrupted", f"stopped by signal {stop.signal} after step {done}", EXIT_INTERRUPTED
    except PlatoonError as err:  # any other failure the package names
        status, reason, code = "failed", str(err), EXIT_FAILED
    except Exception as err:  # noqa: BLE001 - a bug or an unforeseen failure: a finalized bag that says so
        status, reason, code = "crashed", _one_line(err), EXIT_FAILED
    finally:
        try:
            summary = world.close(status, reason) if world is not None else {"status": status, "reason": reason}
        except Exception as err:  # noqa: BLE001 - the summary must still be written
            summary = {"status": "crashed", "reason": f"finalizing the run: {_one_line(err)}"}
        if summary["status"] != status and code in (EXIT_OK, EXIT_FAULTS, EXIT_INTERRUPTED):
            code = EXIT_FAILED  # the bag could not be finalized
        if summary_file:
            tmp = Path(summary_file + ".tmp")
            tmp.write_text(jsonout.dumps(summary))
            tmp.replace(summary_file)
        elif summary["reason"]:
            print(f"world_node: {summary['status']}: {summary['reason']}", file=sys.stderr)
        if world is not None:
            sumo_world.close(world.sumo)
        if services is not None:
            services.stop()
        with bounded_teardown("world_node", lambda: code):
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    return code


def _one_line(err: BaseException) -> str:
    """``Type: message``, first line, at most 300 characters."""
    text = str(err).strip().splitlines()
    line = f"{type(err).__name__}: {text[0]}" if text else type(err).__name__
    return line if len(line) <= 300 else line[:297] + "..."


def _stop_reason(path: str) -> str:
    """The launcher's one-line reason for stopping the run (written before its SIGINT), or ""."""
    if not path:
        return ""
    try:
        with open(path, "rb") as f:
            text = f.read(1000).decode("utf-8", "replace")
    except OSError:
        return ""
    lines = text.strip().splitlines()
    return lines[0] if lines else ""


def main_exit() -> None:
    sys.exit(main())
