"""The ring-road wave as Stern et al. (2018) ran it: 22 IDM drivers on a 230 m ring form a stop-and-go
wave by themselves (Sugiyama et al. 2008); once it has formed, vehicle 1 engages FollowerStopper.

Scenarios: ``config/experiments/ring_wave_idm.yaml`` (the control: 22 drivers throughout) and
``ring_wave_follower_stopper.yaml`` (vehicle 1 switches from IDM to FollowerStopper at
``ENGAGE`` s: ``vehicles.overrides`` with ``from_time``). v_des is chosen as the field experiment
chose it, from the measured mean speed of the wave: the control run's mean speed over ``BEFORE``,
rounded to 0.01 m/s. The statistic is the field experiment's: the standard deviation of every
vehicle's velocity pooled over an interval, before (``BEFORE``) and after (``AFTER``) engagement.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from platoon_ros.analysis import Series
from platoon_ros.experiments.common import (
    Check,
    LinearResult,
    Outcome,
    fmt,
    linear_analysis,
    load,
    run_and_read,
    velocity_mean,
    velocity_std,
)
from platoon_ros.model.spec import Model, Scenario, Switch

NAME = "ring_wave"
HUMAN, AUTOMATED = "ring_wave_idm", "ring_wave_follower_stopper"
ENGAGE = 400.0  # s: vehicle 1's from_time in ring_wave_follower_stopper.yaml (the wave has formed by ~250 s)
BEFORE = (300.0, ENGAGE)  # s: the formed wave, vehicle 1 still a driver; v_des is its mean speed
SETTLE = 150.0  # s: the after window starts this long after engagement
QUICK_DURATION = 600.0  # s: the after window [550, 600] s
WAVE_STD = 1.0  # m/s: a pooled velocity std above this is a stop-and-go wave
STOPPED = 0.5  # m/s: a wave in which some vehicle drops below this is stop-and-go
DISSIPATED_STD = 0.1  # m/s: below this the flow is smooth
STERN_REDUCTION = 0.808  # Stern et al. 2018: velocity std down by up to 80.8 % with the AV in control


def scenarios(quick: bool) -> dict[str, Scenario]:
    """Both scenarios as shipped (v_des as in the file, before it is measured)."""
    extra = [f"simulation.duration={QUICK_DURATION}"] if quick else []
    return {n: load(n, extra) for n in (HUMAN, AUTOMATED)}


def with_v_des(s: Scenario, v_des: float) -> Scenario:
    """``s`` with every FollowerStopper switch's v_des set, resolved (and checked) again."""
    from platoon_ros.scenario import resolve

    def set_v(w: Switch) -> Switch:
        if w.model.type != "follower_stopper":
            return w
        return replace(w, model=Model(w.model.type, {**w.model.params, "v_des": v_des}))

    switches = tuple(set_v(w) for w in s.vehicles.switches)
    return resolve(replace(s, vehicles=replace(s.vehicles, switches=switches)).to_dict())


def _window(s: Series, start: float, end: float) -> np.ndarray:
    t = s.time
    return (t >= start - 1e-9) & (t < end - 1e-9)


def run(out: Path, backend: str, quick: bool, progress: Any = print) -> Outcome:
    from platoon_ros.plots import research, runs

    sc = scenarios(quick)
    bags = out / "bags" / NAME
    human = run_and_read({HUMAN: sc[HUMAN]}, bags, backend, progress)[HUMAN]
    measured = float(np.mean(human.velocity[_window(human, *BEFORE)]))  # the wave's mean speed
    v_des = round(measured, 2)
    automated = with_v_des(sc[AUTOMATED], v_des)
    auto = run_and_read({AUTOMATED: automated}, bags, backend, progress)[AUTOMATED]
    duration = float(human.time[-1])
    after = (ENGAGE + SETTLE, duration)
    std_before = {"idm": velocity_std(human, *BEFORE), "fs": velocity_std(auto, *BEFORE)}
    std_after = {"idm": velocity_std(human, *after), "fs": velocity_std(auto, *after)}
    reduction = 1.0 - std_after["fs"] / std_before["fs"] if std_before["fs"] > 0 else None
    in_before, in_after = _window(human, *BEFORE), human.time >= after[0] - 1e-9
    engaged = auto.time < ENGAGE - 1e-9
    same_before = bool(np.array_equal(human.velocity[engaged], auto.velocity[engaged]))
    lin = linear_analysis(sc[HUMAN], string=False)
    lin_fs = linear_analysis(automated, string=False)  # after its last switch (model.schedule)
    numbers = _numbers(human, auto, std_before, std_after, in_before, in_after, after, reduction, lin, lin_fs)
    numbers.update(engage_s=ENGAGE, v_des_mps=v_des, measured_wave_speed_mps=measured, same_before=same_before)
    fig_dir = out / "figures" / NAME
    figures = {
        "heatmap": research.headway_heatmaps(
            [(human, "22 IDM drivers"), (auto, f"vehicle 1 engages FollowerStopper at {ENGAGE:g} s")],
            fig_dir / "headway_heatmap",
            "Ring-road wave: headway of every vehicle over time",
        ),
        "space_time_idm": runs.space_time(human, fig_dir / "space_time_idm", "22 IDM drivers on a 230 m ring"),
        "space_time_fs": runs.space_time(auto, fig_dir / "space_time_follower_stopper", "FollowerStopper from 400 s"),
    }
    slowest = numbers["min_velocity_mps"]
    checks = [
        Check(
            f"22 IDM drivers on the 230 m ring form a stop-and-go wave by themselves (pooled velocity std > "
            f"{WAVE_STD:g} m/s and some vehicle below {STOPPED:g} m/s in [{BEFORE[0]:g}, {BEFORE[1]:g}) s)",
            std_before["idm"] > WAVE_STD and slowest["before"]["idm"] < STOPPED,
        ),
        Check(
            f"up to {ENGAGE:g} s the automated ring is the drivers' ring, bit for bit (vehicle 1 still an IDM driver)",
            same_before,
        ),
        Check(
            f"once engaged, FollowerStopper dissipates the wave (pooled velocity std < {DISSIPATED_STD:g} m/s "
            f"in [{after[0]:g}, {after[1]:g}] s)",
            std_after["fs"] < DISSIPATED_STD,
        ),
        Check(
            f"without it the wave stays (control: std > {WAVE_STD:g} m/s in [{after[0]:g}, {after[1]:g}] s)",
            std_after["idm"] > WAVE_STD,
        ),
    ]
    if lin.available:
        checks.append(
            Check("the linearised IDM ring is unstable (it predicts the wave)", lin.analysis.verdict == "unstable")
        )
    if lin_fs.available:
        checks.append(
            Check(
                "the linearised ring after the switch is stable, as the run settles "
                f"(one-step map: {lin_fs.analysis.discrete_verdict})",
                lin_fs.analysis.discrete_verdict == "stable" and std_after["fs"] < DISSIPATED_STD,
            )
        )
    disagreements = [
        f"The reduction of the velocity std is {fmt(100 * reduction if reduction is not None else None, 1)} % "
        f"here against up to {100 * STERN_REDUCTION:.1f} % in the field: the model has no driver noise, "
        "so once the wave has been absorbed the controlled flow is steady.",
    ]
    if not lin_fs.available:
        disagreements.append(
            f"The linear analysis has no equilibrium for the ring after the switch ({lin_fs.note}), yet the "
            f"simulation settles at {numbers['velocity_mean_mps']['after']['fs']:.3f} m/s: beyond dx_3 "
            "FollowerStopper commands v_des whatever its gap, so its equilibrium gap is not determined by its "
            "law (any gap above dx_3 will do) and the solver, which looks for each law's gap at a common "
            "speed, finds none; there is no linear prediction for that ring."
        )
    elif lin_fs.analysis.jacobian.kinks:
        disagreements.append(
            "In the ring after the switch, vehicle(s) "
            f"{', '.join(str(i + 1) for i in lin_fs.analysis.jacobian.kinks)} sit on a kink of their law: the "
            "linear numbers are for the average of the one-sided slopes."
        )
    md = _markdown(numbers, std_before, std_after, after, reduction, lin)
    return Outcome(NAME, "Ring-road wave (Sugiyama 2008, Stern 2018)", numbers, figures, md, checks, disagreements)


def _numbers(
    human: Series,
    auto: Series,
    std_before: dict[str, float],
    std_after: dict[str, float],
    in_before: np.ndarray,
    in_after: np.ndarray,
    after: tuple[float, float],
    reduction: float | None,
    lin: LinearResult,
    lin_fs: LinearResult,
) -> dict[str, Any]:
    def both(f: Any) -> dict[str, float]:
        return {"idm": f(human), "fs": f(auto)}

    return {
        "before_window_s": list(BEFORE),
        "after_window_s": list(after),
        "velocity_std_mps": {"before": std_before, "after": std_after},
        "velocity_mean_mps": {
            "before": both(lambda s: float(np.mean(s.velocity[in_before]))),
            "after": both(lambda s: velocity_mean(s, after[0])),
        },
        "min_velocity_mps": {
            "before": both(lambda s: float(s.velocity[in_before].min())),
            "after": both(lambda s: float(s.velocity[in_after].min())),
        },
        "reduction": reduction,
        "reduction_against_control": 1.0 - std_after["fs"] / std_after["idm"] if std_after["idm"] > 0 else None,
        "source_reduction": STERN_REDUCTION,
        "linear_idm_ring": None
        if not lin.available
        else {
            "max_real_per_s": lin.analysis.max_real,
            "verdict": lin.analysis.verdict,
            "spectral_radius": lin.analysis.spectral_radius,
            "discrete_growth_per_s": lin.analysis.discrete_growth,
            "equilibrium_velocity_mps": lin.analysis.equilibrium.velocity,
        },
        "linear_follower_stopper_ring": {"note": lin_fs.note}
        if not lin_fs.available
        else {
            "max_real_per_s": lin_fs.analysis.max_real,
            "discrete_growth_per_s": lin_fs.analysis.discrete_growth,
            "verdict": lin_fs.analysis.discrete_verdict,
            "kinks": [i + 1 for i in lin_fs.analysis.jacobian.kinks],
        },
    }


def _markdown(
    n: dict[str, Any],
    std_before: dict[str, float],
    std_after: dict[str, float],
    after: tuple[float, float],
    reduction: float | None,
    lin: LinearResult,
) -> list[str]:
    mean, slow = n["velocity_mean_mps"], n["min_velocity_mps"]
    control = n["reduction_against_control"]
    pct, pct_control = (fmt(None if r is None else 100 * r, 1) for r in (reduction, control))
    b, a = f"[{BEFORE[0]:g}, {BEFORE[1]:g}) s", f"[{after[0]:g}, {after[1]:g}] s"
    md = [
        "Sugiyama et al. (2008) drove 22 cars on a 230 m ring: a stop-and-go wave formed without any "
        "bottleneck. Stern et al. (2018) engaged one automated car running FollowerStopper once the wave had "
        "formed; they report the velocity standard deviation of all vehicles falling by up to "
        f"{100 * STERN_REDUCTION:.1f} %. "
        "Here the drivers are IDM with T = 1 s (FLOW's ring benchmark); the automated car is vehicle 1.",
        "",
        "The uniform flow is linearly unstable: the 0..1 m initial perturbation grows into the drivers' own "
        f"stop-and-go wave (no braking, no disturbance). At t = {ENGAGE:g} s vehicle 1 switches from IDM to "
        f"FollowerStopper (`vehicles.overrides` with `from_time: {ENGAGE:g}`). Its v_des is the wave's mean speed "
        f"measured in the control run over {b}, {n['measured_wave_speed_mps']:.4f} m/s, rounded: "
        f"**v_des = {n['v_des_mps']:.2f} m/s**, as the field experiment chose it from the measured mean speed.",
        "",
        f"| run | velocity std, {b} [m/s] | velocity std, {a} [m/s] | mean speed before / after [m/s] "
        "| slowest vehicle before / after [m/s] |",
        "|---|---|---|---|---|",
        f"| 22 IDM (control) | {std_before['idm']:.3f} | {std_after['idm']:.3f} | {mean['before']['idm']:.3f} / "
        f"{mean['after']['idm']:.3f} | {slow['before']['idm']:.3f} / {slow['after']['idm']:.3f} |",
        f"| FollowerStopper from {ENGAGE:g} s | {std_before['fs']:.3f} | {std_after['fs']:.3f} | "
        f"{mean['before']['fs']:.3f} / {mean['after']['fs']:.3f} | {slow['before']['fs']:.3f} / "
        f"{slow['after']['fs']:.3f} |",
        "",
        f"Reduction of the velocity std after engagement: **{pct} %** "
        f"against the same run before it (field experiment: up to {100 * STERN_REDUCTION:.1f} %); against the "
        f"control over the same window: {pct_control} %. "
        "After engagement the whole ring drives at v_des.",
        "",
    ]
    if lin.available:
        q = lin.analysis
        md += [
            f"Linear analysis of the IDM ring (`model.linear`): equilibrium speed {q.equilibrium.velocity:.3f} m/s, "
            f"largest real part {q.max_real:.4f} 1/s ({q.verdict}), one-step spectral radius "
            f"{fmt(q.spectral_radius, 6)} (growth {fmt(q.discrete_growth, 4)} 1/s).",
            "",
        ]
    else:
        md += [f"Linear analysis of the IDM ring: not available ({lin.note}).", ""]
    fs = n["linear_follower_stopper_ring"]
    if "verdict" in fs:
        md += [
            f"Linear analysis of the ring after the switch: one-step map {fs['verdict']} "
            f"(growth {fmt(fs['discrete_growth_per_s'], 4)} 1/s); FollowerStopper's gap is free beyond dx_3, "
            "so its equilibrium is found at the speed where the drivers' gaps leave it an admissible one.",
            "",
        ]
    return md
