"""The laws the experiments compare and how their scenarios are built: one scenario file per law
(``config/experiments/open_<law>.yaml``, the paper's sinusoidal open road), with an impairment, a
leader profile or a ring added by ``--set``-style overrides, so each run's bag holds its full
resolved scenario. Table 1 extended (``table1x``) and ``platoon stability`` against simulation
(``agreement``) both build their runs here."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from platoon_ros.experiments.common import LinearResult, load
from platoon_ros.model.spec import Scenario

LAWS = ("ovm", "povm", "tovm", "fovm", "idm", "acc", "cacc_ploeg", "cacc_path", "follower_stopper")
LABELS = {
    "ovm": "OVM",
    "povm": "P-OVM",
    "tovm": "T-OVM",
    "fovm": "F-OVM",
    "idm": "IDM",
    "acc": "ACC",
    "cacc_ploeg": "CACC (Ploeg)",
    "cacc_path": "CACC (PATH)",
    "follower_stopper": "FollowerStopper",
}
IMPAIRMENTS = {
    "none": [],
    "delay_0p2": ["network.leader.delay=0.2"],
    "delay_0p5": ["network.leader.delay=0.5"],
    "loss_10": ["network.leader.loss=0.1", "network.predecessor.loss=0.1"],
    "lag_0p5": ["dynamics.tau=0.5"],
}
IMPAIRMENT_LABELS = {
    "none": "none",
    "delay_0p2": "leader delay 0.2 s",
    "delay_0p5": "leader delay 0.5 s",
    "loss_10": "10 % loss",
    "lag_0p5": r"lag $\tau$ = 0.5 s",
}
AMPLITUDE = 0.1  # m/s: a leader oscillation small enough for the linear range
PAPER_PERIOD = 10.0
LONGEST = 60.0  # s: the longest forcing period (a peak at a lower frequency is forced here)
CYCLES = 3  # whole periods in a measuring window
# decay rate x settling time: identical followers repeat an eigenvalue N - 1 times (a Jordan chain),
# so a transient decays as t^(N-2) exp(-r t); x^8 exp(-x) / 8! < 1e-4 at x = 25
SETTLE = 25.0
# the ring of the same N and headway as the open road (L = 220 m, N = 10, h = 22 m)
RING = ["road={type: ring, length: 220.0}", "leader={type: ring_follow}"]


def plain(impairment: str) -> str:
    """The impairment's label for markdown (no mathtext)."""
    return IMPAIRMENT_LABELS[impairment].replace(r"$\tau$", "tau")


def leader(amplitude: float, period: float, duration: float) -> list[str]:
    """Overrides: the open road's leader at 15 + amplitude sin(2 pi t / period) m/s for ``duration`` s."""
    return [f"leader.amplitude={amplitude!r}", f"leader.period={period!r}", f"simulation.duration={duration!r}"]


def scenario(law: str, name: str, impairment: str = "none", extra: Sequence[str] = (), base: str = "") -> Scenario:
    """``config/experiments/open_<base or law>.yaml`` with the impairment's and ``extra`` overrides, named ``name``."""
    return load(f"open_{base or law}", [*IMPAIRMENTS[impairment], *extra], rename=name)


def forcing(lin: LinearResult, settle_cap: float = 300.0) -> dict[str, dict[str, float]]:
    """The two forcings of one law: 'peak' (the linear peak's frequency, period <= LONGEST) and 'paper'
    (p = 10 s); each with its period, the settling time (:data:`SETTLE` over the slowest decay rate
    of the one-step map, 20..``settle_cap`` s) and the run's duration (settling plus CYCLES periods)."""
    a = lin.analysis
    peak = a.string["discrete"].head_to_tail.omega
    rho = float(np.abs(a.discrete_eigenvalues).max()) if a.discrete_eigenvalues.size else 0.0
    decay = -math.log(rho) / a.platoon.dt if 0 < rho < 1 else 0.0
    settle = float(min(settle_cap, max(20.0, SETTLE / decay if decay > 0 else settle_cap)))
    out = {}
    for which, period in (("peak", min(LONGEST, 2.0 * math.pi / peak)), ("paper", PAPER_PERIOD)):
        period = round(period, 1)
        out[which] = {"period": period, "settle": settle, "duration": round(settle + CYCLES * period, 1)}
    return out
