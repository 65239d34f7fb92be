"""The paper's control laws written out plainly: the reference the controllers are checked against.

This was ``platoon_ros.model.control`` before the laws became controllers
(``platoon_ros.model.controllers``); the tests keep it as an independent statement of the
paper's equations, laid out differently from the controllers (one function per law, the
ring closure apart).

Numbering follows the paper: vehicles 1..N from the back, N is the platoon leader.
``vehicles_to_leader`` is N - i for follower i. Every function takes numpy arrays or
floats and returns the commanded acceleration (m/s^2); the in-process engine calls them
on whole arrays of vehicles and runs, a vehicle node on one vehicle's scalars.
"""

from __future__ import annotations

MODELS = ("ovm", "povm", "tovm", "fovm")


def ovm(V, a, headway, velocity):
    """OVM (Bando): a [V(x_{i+1} - x_i) - v_i]."""
    return a * (V(headway) - velocity)


def povm(V, a, leader_gap, vehicles_to_leader, velocity):
    """P-OVM, look to the leader: a [V((x_N - x_i) / (N - i)) - v_i]."""
    return a * (V(leader_gap / vehicles_to_leader) - velocity)


def tovm(V, a, b, headway, leader_gap, vehicles_to_leader, velocity):
    """T-OVM: a [V(x_{i+1} - x_i) - v_i] + b [V((x_N - x_i) / (N - i)) - v_i]."""
    return a * (V(headway) - velocity) + b * (V(leader_gap / vehicles_to_leader) - velocity)


def fovm(V, a, b, headway, two_ahead_gap, velocity):
    """F-OVM (Lenz, two vehicles ahead): a [V(x_{i+1} - x_i) - v_i] + b [V((x_{i+2} - x_i) / 2) - v_i]."""
    return a * (V(headway) - velocity) + b * (V(0.5 * two_ahead_gap) - velocity)


def follower_acceleration(
    model, V, a, b, position, velocity, predecessor_position, leader_position, second_ahead_position, vehicles_to_leader
):
    """Acceleration of a follower under ``model``; inputs the law does not use may be None."""
    if model == "ovm":
        return ovm(V, a, predecessor_position - position, velocity)
    if model == "povm":
        return povm(V, a, leader_position - position, vehicles_to_leader, velocity)
    if model == "tovm":
        return tovm(V, a, b, predecessor_position - position, leader_position - position, vehicles_to_leader, velocity)
    if model == "fovm":
        return fovm(V, a, b, predecessor_position - position, second_ahead_position - position, velocity)
    raise ValueError(f"unknown model {model!r}")


def ring_leader_acceleration(model, V, a, b, position, velocity, ahead_position, second_ahead_position):
    """The ring leader's closure, following vehicle 1 (positions already shifted by +L).

    OVM with sensitivity a for ovm and povm, a + b for tovm (the paper's Theorems 3.2, 3.3);
    fovm applies its own law with ring wrap.
    """
    if model in ("ovm", "povm"):
        return ovm(V, a, ahead_position - position, velocity)
    if model == "tovm":
        return ovm(V, a + b, ahead_position - position, velocity)
    if model == "fovm":
        return fovm(V, a, b, ahead_position - position, second_ahead_position - position, velocity)
    raise ValueError(f"unknown model {model!r}")


def inputs_of(model: str, road: str, vehicle_id: int, count: int) -> tuple[int, ...]:
    """The vehicles whose broadcasts vehicle ``vehicle_id`` needs, in the order the law uses them.

    Followers: ovm -> (i+1,), povm -> (N,), tovm -> (i+1, N) (one topic when i+1 = N),
    fovm -> (i+1, i+2) (wrapping on the ring). The ring leader listens to vehicle 1
    (and 2 for fovm); the open-road leader is prescribed and listens to nobody.
    """
    n, i = count, vehicle_id

    def wrap(k: int) -> int | None:
        if k <= n:
            return k
        return k - n if road == "ring" else None

    if i == n:
        if road != "ring":
            return ()
        return (wrap(n + 1), wrap(n + 2)) if model == "fovm" else (wrap(n + 1),)
    if model == "ovm":
        wanted = (i + 1,)
    elif model == "povm":
        wanted = (n,)
    elif model == "tovm":
        wanted = (i + 1, n)
    elif model == "fovm":
        wanted = (i + 1, wrap(i + 2))
    else:
        raise ValueError(f"unknown model {model!r}")
    out: list[int] = []
    for k in wanted:
        if k is not None and k not in out:
            out.append(k)
    return tuple(out)
