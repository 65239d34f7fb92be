"""Test-only (test_adversarial_world.py): real vehicle processes that send poisoned messages.

Put this directory first on PYTHONPATH and set, for the run,

- ``PLATOON_TEST_POISON=VID:STEP:VALUE[,...]``: vehicle VID's command for world step STEP
  carries the acceleration VALUE (a float: ``nan``, ``inf``, ``1e6``) instead of its own, or
  is cut to 30 bytes (``truncate``) or names the next vehicle's id (``vehicle``);
- ``PLATOON_TEST_POISON_EVENT=VID:KIND:FIELD[,...]``: vehicle VID's events of kind KIND get
  FIELD spoiled: ``detail`` (2000 characters), ``vehicle`` (claims vehicle VID + 1) or
  ``step`` (10**12).

Only vehicle processes are touched (``platoon_ros.ros.vehicle_node`` on their command line);
nothing else about them changes.
"""

import os
import sys

_COMMANDS = os.environ.get("PLATOON_TEST_POISON", "")
_EVENTS = os.environ.get("PLATOON_TEST_POISON_EVENT", "")
if (_COMMANDS or _EVENTS) and "platoon_ros.ros.vehicle_node" in getattr(sys, "orig_argv", sys.argv):
    from platoon_ros import cdr
    from platoon_ros.ros import wire

    if _COMMANDS:
        _POISON = {(int(v), int(s)): x for v, s, x in (item.split(":") for item in _COMMANDS.split(","))}
        _command = wire.acceleration_command

        def _poisoned_command(stamp_ns, vehicle_id, step, acceleration, mode):
            how = _POISON.get((vehicle_id, step))
            if how == "truncate":  # not CDR of a whole command
                return _command(stamp_ns, vehicle_id, step, acceleration, mode)[:30]
            if how == "vehicle":  # another vehicle's id
                return _command(stamp_ns, vehicle_id + 1, step, acceleration, mode)
            return _command(stamp_ns, vehicle_id, step, acceleration if how is None else float(how), mode)

        wire.acceleration_command = _poisoned_command
    if _EVENTS:
        _SPOIL = {(int(v), k): f for v, k, f in (item.split(":") for item in _EVENTS.split(","))}
        _event = cdr.world_event

        def _poisoned_event(stamp_ns, step, category, kind, vehicle_id, value, detail):
            field = _SPOIL.get((vehicle_id, kind))
            if field == "detail":
                detail = "x" * 2000
            elif field == "vehicle":
                vehicle_id += 1
            elif field == "step":
                step = 10**12
            return _event(stamp_ns, step, category, kind, vehicle_id, value, detail)

        cdr.world_event = _poisoned_event
