"""Fault injection and the receiver's safety layer, as pure, deterministic plans.

A scenario's ``faults:`` list is a timeline of injected faults (README "Faults and failure
behaviour"); its ``safety:`` mapping sets how vehicles and the world answer them.

Faults on the channel act per sender, like the channel model (``model.channel``): one
broadcast is one transmission, so every receiver of sender k gets the same copies.

- ``outage`` / ``drop``: messages sent (described) in the interval are never delivered.
- ``reorder``: in the interval, messages s and s + 1 (s = start, start + 2, ...) swap: s
  arrives late, right after s + 1, and receivers drop it as out of order.
- ``duplicate``: each copy published at a slot of the interval is published twice.
- ``corrupt``: the message described at a step of the interval carries NaN, inf, a position
  jump, or a stamp from the future or the past.
- ``clock_skew``: the sender's clock is off, so the stamps of its messages are shifted.
- ``kill_vehicle``: the vehicle's process dies; the world answers its step under the
  timeout policy (:func:`timeout_acceleration`).

Receivers check every copy (:func:`validate_broadcast`) and keep the newest valid one; a
follower whose leader message is older than the limit falls back to OVM
(``model.degradation``). :class:`FaultPlan` works all of this out in advance from the
scenario: :attr:`FaultPlan.link` is what the world publishes each slot,
:attr:`FaultPlan.channel` what receivers hold after validation, :attr:`FaultPlan.degraded`
the slots at which followers run OVM. The in-process engine delivers from
``FaultPlan.channel``, which is why a lockstep ROS run under faults can equal it.

The package by job: ``kinds`` (names and defaults), ``validation`` (the scenario's ``faults:`` and
``safety:``), ``receivers`` (a receiver's checks),
``timeout`` (the timeout policy), ``copies`` and ``plan`` (:class:`FaultPlan`). Every name is here.
"""

from __future__ import annotations

from platoon_ros.model.faults.copies import Copy, Corruption, Rejection, corrupt
from platoon_ros.model.faults.kinds import (
    _COMMON,
    _DEFAULT_MAGNITUDE,
    _DROP_SALT,
    _EPS,
    _KIND_KEYS,
    CORRUPT_FIELDS,
    CORRUPTIONS,
    FALLBACK_LAW,
    FAULT,
    FAULT_KINDS,
    LEADER_LAWS,
    REACTION,
    SAFETY_DEFAULTS,
    TIMEOUT_POLICIES,
)
from platoon_ros.model.faults.plan import FaultPlan, newest_delivered
from platoon_ros.model.faults.receivers import (
    Held,
    Receiver,
    ReceiverLimits,
    slot_limit,
    slot_rejection,
    stamp_rejection,
    validate_broadcast,
)
from platoon_ros.model.faults.timeout import timeout_acceleration
from platoon_ros.model.faults.validation import validate_faults, validate_safety

__all__ = [
    "CORRUPTIONS",
    "CORRUPT_FIELDS",
    "FALLBACK_LAW",
    "FAULT",
    "FAULT_KINDS",
    "LEADER_LAWS",
    "REACTION",
    "SAFETY_DEFAULTS",
    "TIMEOUT_POLICIES",
    "_COMMON",
    "_DEFAULT_MAGNITUDE",
    "_DROP_SALT",
    "_EPS",
    "_KIND_KEYS",
    "Copy",
    "Corruption",
    "FaultPlan",
    "Held",
    "Receiver",
    "ReceiverLimits",
    "Rejection",
    "corrupt",
    "newest_delivered",
    "slot_limit",
    "slot_rejection",
    "stamp_rejection",
    "timeout_acceleration",
    "validate_broadcast",
    "validate_faults",
    "validate_safety",
]
