"""The stability analysis of one resolved scenario, as a plain dict (what ``platoon stability`` prints).

ROS-free. Ring: linear stability about the (delayed) relative equilibrium, continuous and
discrete time, beside the closed-form criterion of the matching theorem. Open road: the
followers' stability and the string stability (frequency responses at the leader's period).
"""

from __future__ import annotations

import math

import numpy as np

from platoon_ros.model import delay as dl
from platoon_ros.model import schedule
from platoon_ros.model import stability as st
from platoon_ros.model import string_stability as ss
from platoon_ros.model.platoon import Platoon
from platoon_ros.model.spec import Scenario

NEUTRAL_TOL = 1e-9


def verdict(growth: float) -> str:
    """'stable' / 'unstable' / 'neutral' from a growth rate (1/s)."""
    if growth < -NEUTRAL_TOL:
        return "stable"
    if growth > NEUTRAL_TOL:
        return "unstable"
    return "neutral"


def _complex_list(values, k: int = 6) -> list[list[float]]:
    return [[float(z.real), float(z.imag)] for z in list(values)[:k]]


def scenario_terms(p: Platoon) -> tuple[st.Terms, dict]:
    """The platoon's terms and the keyword arguments that fix its equilibrium."""
    terms = st.platoon_terms(p.model, p.a, p.b, p.count, p.ring, p.ring_length or 0.0)
    kwargs = {"ring_length": p.ring_length} if p.ring else {"leader_velocity": p.leader.v0}
    return terms, kwargs


def link_delays(s: Scenario) -> dict[str, float]:
    links = {lk: getattr(s.network, lk) for lk in st.LINKS}
    return {lk: float(link.delay) for lk, link in links.items() if link.delay > 0}


def analyse(s: Scenario, critical_delays: bool = False, omega_max: float = 4.0) -> dict:
    """Everything ``platoon stability`` reports for a resolved scenario (JSON-ready)."""
    p = Platoon.from_scenario(s)
    terms, eq_kwargs = scenario_terms(p)
    delays = link_delays(s)
    try:
        lin = st.linearise_about(terms, p.V, delays, **eq_kwargs)
    except st.EquilibriumError as err:
        from platoon_ros.scenario import ScenarioError

        raise ScenarioError(f"{s.name}: {err}") from None
    eq = lin.equilibrium
    assert eq is not None  # linearise_about always sets it
    impaired = [lk for lk in st.LINKS if getattr(s.network, lk).jitter > 0 or getattr(s.network, lk).loss > 0]
    roots = dl.rightmost_roots(lin)
    # the engine's channel delays by whole steps: discrete time linearises about that delay's equilibrium
    steps = {lk: int(round(tau / p.dt)) for lk, tau in delays.items()}
    lin_d = (
        lin
        if all(abs(n * p.dt - delays[lk]) < 1e-12 for lk, n in steps.items())
        else st.linearise_about(terms, p.V, {lk: n * p.dt for lk, n in steps.items()}, **eq_kwargs)
    )
    rho = st.spectral_radius(lin_d, p.dt)
    disc_growth = math.log(rho) / p.dt if rho > 0 else -math.inf
    out: dict = {
        "scenario": s.name,
        "model": p.model,
        "road": "ring" if p.ring else "open",
        "N": p.count,
        "a": p.a,
        "b": p.b,
        "dt": p.dt,
        "delay": {
            lk: {"seconds": delays.get(lk, 0.0), "steps": int(round(delays.get(lk, 0.0) / p.dt))} for lk in st.LINKS
        },
        "ignored_impairments": impaired,
        "equilibrium": {
            "velocity": eq.velocity,
            "headway_min": float(np.nanmin(eq.headway)),
            "headway_max": float(np.nanmax(eq.headway)),
            "headways": [None if math.isnan(h) else float(h) for h in eq.headway],
            "perceived_gap_min": float(eq.gap.min()),
            "perceived_gap_max": float(eq.gap.max()),
            "V_prime_min": float(eq.slope.min()),
            "V_prime_max": float(eq.slope.max()),
            "uniform": bool(np.nanmax(eq.headway) - np.nanmin(eq.headway) < 1e-9),
        },
        "continuous": {
            "max_real_part": roots.max_real_part,
            "verdict": verdict(roots.max_real_part),
            "method": (
                "eigenvalues of the linearised system"
                if not lin.K
                else f"Chebyshev discretisation of the DDE generator (M = {roots.chebyshev_nodes}) "
                f"+ Newton on det Delta(lambda) = 0"
            ),
            "rightmost_roots": _complex_list(roots.roots),
            "zero_mode_excluded": p.ring,
        },
        "discrete": {
            "spectral_radius": rho,
            "growth_rate": disc_growth,
            "verdict": verdict(disc_growth),
            "method": "one-step map of forward Euler velocity + Heun position"
            + (", augmented with the channel's delay line" if lin_d.K else ""),
            "state_dimension": st.one_step_map(lin_d, p.dt)[0].shape[0],
            "zero_mode_excluded": p.ring,
        },
    }
    if p.ring_length is not None:
        vp_uniform = float(p.V.derivative(p.ring_length / p.count))
        crit = st.ring_criterion(p.model, p.a, p.b, vp_uniform)
        c = crit.as_dict()
        c["V_prime"] = vp_uniform
        c["agrees_with_finite_N"] = crit.stable == (out["continuous"]["verdict"] == "stable")
        c["note"] = (
            "criterion is for the undelayed uniform equilibrium"
            if delays
            else (f"asymptotic in N: finite N = {p.count} can differ" if crit.asymptotic else "")
        )
        out["criterion"] = c
    else:
        A, period = p.leader.amplitude, p.leader.period
        assert A is not None and period is not None  # validated: the open road's leader is a sinusoid
        omega = 2.0 * math.pi / period
        pred_d = ss.predicted_amplitudes(lin_d, A, period, p.dt)
        pred_c = ss.predicted_amplitudes(lin, A, period)
        grid = np.linspace(omega_max / 400, omega_max, 400)
        htt = ss.head_to_tail(lin_d, grid, p.dt)
        lo, hi, within = ss.linear_range(lin_d, p.V, A, period, p.dt)
        out["string"] = {
            "period": period,
            "omega": omega,
            "amplitude": A,
            "predicted_headway_amplitude_discrete": pred_d.tolist(),
            "predicted_headway_amplitude_continuous": pred_c.tolist(),
            "head_to_tail_at_omega": float(ss.head_to_tail(lin_d, omega, p.dt)[0]),
            "head_to_tail_max": float(htt.max()),
            "head_to_tail_argmax_omega": float(grid[np.argmax(htt)]),
            "string_stable": bool(htt.max() <= 1.0 + 1e-12),
            "perceived_gap_range": [lo, hi],
            "linear_range": within,
        }
    if critical_delays:
        out["critical_delay"] = {}
        for lk in st.LINKS:
            cont = dl.critical_delay(terms, p.V, lk, eq_kwargs)
            disc = dl.discrete_critical_delay(terms, p.V, lk, eq_kwargs, p.dt)
            out["critical_delay"][lk] = {
                "continuous": None if not cont.finite else cont.value,
                "continuous_searched_to": cont.searched_to,
                "discrete_steps": disc.steps,
                "discrete": None if not disc.finite else disc.value,
                "discrete_searched_to": disc.searched_to,
            }
    return out


def law_report(s: Scenario) -> dict:
    """Any law, a mixed platoon or an actuator lag: the numerical linearisation of every vehicle's
    controller (``model.linear.analyse_scenario``), what ``platoon stability --json`` prints for it.
    InputError if it cannot be linearised."""
    from platoon_ros.errors import InputError
    from platoon_ros.model import linear

    what = "a mixed platoon" if s.vehicles.overrides or s.vehicles.switches else s.model.type
    try:
        r = linear.analyse_scenario(s)
    except (InputError, linear.EquilibriumError) as err:
        raise InputError(f"stability of {what}: {err}") from None
    links = {"leader": s.network.leader, "predecessor": s.network.predecessor}
    impaired = [name for name, lk in links.items() if lk.jitter > 0 or lk.loss > 0]
    out = {
        "scenario": s.name,
        "model": s.model.type,
        "method": "numerical linearisation of every vehicle's controller (model.linear.analyse_scenario)",
        "ignored_impairments": impaired,
        **r.as_dict(),
    }
    note = schedule.last_switch_note(s)  # vehicles.overrides with from_time: what is analysed
    if note is not None:
        out["note"] = note
    return out


def numerical_only(s: Scenario) -> bool:
    """A scenario only the numerical linearisation covers: overrides, a lag, or a law beyond the paper's."""
    return bool(s.vehicles.overrides or s.vehicles.switches) or s.dynamics.tau > 0 or s.model.type not in st.MODELS


def report(s: Scenario, critical_delays: bool = False) -> dict:
    """``platoon stability --json`` of a resolved scenario: :func:`analyse` for the paper's laws,
    :func:`law_report` for any other law, a mixed platoon or a lag (as ``platoon stability`` does).
    InputError for critical delays asked of those."""
    from platoon_ros.errors import InputError
    from platoon_ros.model import linear

    if numerical_only(s):
        if critical_delays:
            raise InputError(
                "critical delays: only for the paper's laws (ovm, povm, tovm, fovm) without a lag or overrides"
            )
        return law_report(s)
    out = analyse(s, critical_delays=critical_delays)
    try:  # the same answers by the numerical linearisation every law gets
        out["numerical"] = linear.analyse_scenario(s).as_dict()
    except InputError as err:  # the analytic report above stands on its own
        out["numerical"] = {"error": str(err)}
    return out
