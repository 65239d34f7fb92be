"""The channel plan against an independent oracle: hand-computed tables and a plain loop.

The rule (model/channel.py, README "The channel model"): sender k's message of step s
arrives at slot s + round((delay + u_s jitter) / dt) unless lost (loss draw < loss); a
receiver holds the newest arrived stamp; before that, virtual pre-start messages of steps
s < 0 arrive at s + d, d = round(delay / dt). The draws are the documented ones:
``default_rng([seed, 101, k]).random(steps + 1)`` for jitter, salt 202 for loss.
"""

import numpy as np
import pytest
from conftest import CONFIG

from platoon_ros.model.channel import ChannelPlan, LinkImpairment
from platoon_ros.model.platoon import channel_plan
from platoon_ros.scenario import load_scenario

IDEAL = LinkImpairment()


def draws(seed: int, salt: int, k: int, steps: int) -> list[float]:
    return [float(u) for u in np.random.default_rng([seed, salt, k]).random(steps + 1)]


def oracle_source(steps: int, dt: float, link: LinkImpairment, seed: int, k: int) -> list[int]:
    """The delivered source step per slot, message by message, slot by slot."""
    jitter_u, loss_u = draws(seed, 101, k, steps), draws(seed, 202, k, steps)
    d = round(link.delay / dt)
    messages = []  # (arrival slot, step) of every message that is not lost
    for s in range(steps + 1):
        if loss_u[s] < link.loss:
            continue
        messages.append((s + round((link.delay + jitter_u[s] * link.jitter) / dt), s))
    source = []
    for j in range(steps + 1):
        held = j - d if j < d else -1  # the newest virtual message that has arrived
        for arrival, s in messages:
            if arrival <= j and s > held:
                held = s
        source.append(held)
    return source


# --- tables computed by hand --------------------------------------------------------------


def test_constant_delay_delivers_virtual_then_real_steps():
    plan = ChannelPlan(2, 8, 0.1, IDEAL, LinkImpairment(delay=0.3), seed=7)
    assert plan.source[0].tolist() == [-3, -2, -1, 0, 1, 2, 3, 4, 5]
    assert plan.source[1].tolist() == list(range(9))  # the leader (vehicle 2) has the ideal link
    # a virtual message is the step-0 state extrapolated back at constant velocity, acceleration 0
    x, v, a = np.array([[10.0, 50.0]]), np.array([[2.0, 3.0]]), np.array([[0.5, 0.5]])
    s, xd, vd, ad = plan.delivered(1, 0, x, v, a)
    assert (s, vd, ad) == (-3, 2.0, 0.0) and xd == 10.0 + 2.0 * -3 * 0.1


def test_bernoulli_loss_holds_the_previous_message():
    # loss draws of seed 7, sender 1: steps 3, 5, 6, 7, 8 are below 0.3 and lost
    u = draws(7, 202, 1, 10)
    assert [s for s in range(11) if u[s] < 0.3] == [3, 5, 6, 7, 8]
    plan = ChannelPlan(2, 10, 0.1, IDEAL, LinkImpairment(loss=0.3), seed=7)
    assert plan.source[0].tolist() == [0, 1, 2, 2, 4, 4, 4, 4, 4, 9, 10]
    assert plan.lost[0].tolist() == [s in (3, 5, 6, 7, 8) for s in range(11)]
    assert plan.source[1].tolist() == list(range(11))


def test_jitter_reorders_and_the_newest_stamp_wins():
    # jitter draws of seed 7, sender 1, and the extra slots round(1 + 3 u) they give
    u = draws(7, 101, 1, 10)
    assert [round(x, 3) for x in u] == [0.519, 0.064, 0.189, 0.869, 0.709, 0.714, 0.184, 0.192, 0.55, 0.738, 0.38]
    # arrivals: s0->3, s1->2, s2->4, s3->7, s4->7, s5->8, s6->8, s7->9, s8->11, s9->12, s10->12
    plan = ChannelPlan(2, 10, 0.1, IDEAL, LinkImpairment(delay=0.1, jitter=0.3), seed=7)
    assert plan.arrival[0].tolist() == [3, 2, 4, 7, 7, 8, 8, 9, 11, 12, 12]
    # slot 3: step 0 arrives after step 1 and is not taken; steps past the run never arrive
    assert plan.source[0].tolist() == [-1, -1, 1, 1, 2, 2, 2, 4, 6, 7, 7]


def test_leader_link_applies_to_the_leader_only_through_the_scenario():
    s = load_scenario(
        CONFIG / "ring_povm.yaml",
        [
            "vehicles.count=3",
            "road.length=66",
            "simulation.duration=1",
            "network.leader={delay: 0.1, jitter: 0.3, loss: 0.3}",
            "network.seed=7",
        ],
    )
    plan = channel_plan(s)
    link = LinkImpairment(delay=0.1, jitter=0.3, loss=0.3)
    # sender 3 (the leader), seed 7: step 0 is lost (loss draw 0.137); jitter draws
    # 0.437, 0.331, 0.711, 0.39, 0.129, 0.368, 0.165, 0.843, 0.24, 0.82 for steps 1..10 give
    # arrivals 3, 4, 6, 6, 6, 8, 8, 12, 11, 13
    assert [s for s, u in enumerate(draws(7, 202, 3, 10)) if u < 0.3] == [0]
    assert plan.source[2].tolist() == [-1, -1, -1, 1, 2, 2, 5, 5, 7, 7, 7]
    assert plan.source[2].tolist() == oracle_source(10, 0.1, link, 7, 3)
    assert plan.source[0].tolist() == plan.source[1].tolist() == list(range(11))


# --- the oracle loop over many links ------------------------------------------------------

LINKS = [
    LinkImpairment(0.0, 0.0, 0.0),
    LinkImpairment(0.3, 0.0, 0.0),
    LinkImpairment(0.0, 0.25, 0.0),
    LinkImpairment(0.0, 0.0, 0.4),
    LinkImpairment(0.2, 0.5, 0.0),
    LinkImpairment(0.5, 0.3, 0.25),
    LinkImpairment(0.05, 1.0, 0.6),
    LinkImpairment(1.0, 0.0, 0.9),
]


@pytest.mark.parametrize("link", LINKS, ids=str)
@pytest.mark.parametrize("seed", [1, 7, 12345])
def test_plan_equals_the_oracle_loop(link, seed):
    steps, dt = 60, 0.1
    plan = ChannelPlan(4, steps, dt, leader=LinkImpairment(0.2, 0.2, 0.1), predecessor=link, seed=seed)
    for k in (1, 2, 3):
        assert plan.source[k - 1].tolist() == oracle_source(steps, dt, link, seed, k), k
    assert plan.source[3].tolist() == oracle_source(steps, dt, LinkImpairment(0.2, 0.2, 0.1), seed, 4)
    loss_u = draws(seed, 202, 1, steps)
    assert plan.lost[0].tolist() == [u < link.loss for u in loss_u]


def test_the_oracle_cases_do_exercise_loss_and_reordering():
    # guards the grid above against being vacuous
    link = LinkImpairment(0.05, 1.0, 0.6)
    src = oracle_source(60, 0.1, link, 7, 1)
    held_twice = sum(1 for a, b in zip(src, src[1:]) if a == b and a >= 0)
    jumps = sum(1 for a, b in zip(src, src[1:]) if b - a > 1)
    assert held_twice > 5 and jumps > 5
