"""The ring-road wave: 22 IDM drivers on a 230 m ring form a stop-and-go wave (Sugiyama et al.
2008); one FollowerStopper vehicle (Stern et al. 2018) dissipates it.

Scenarios: ``config/experiments/ring_wave_idm.yaml`` and ``ring_wave_follower_stopper.yaml``; in both,
vehicle 12 brakes to a stop at t = 200 s (a disturbance), so the automated ring has a stop-and-go wave
to dissipate. The statistic is the field experiment's: the standard deviation of every vehicle's
velocity pooled over an interval: just after the braking ([200, 230] s) and late (t >= 300 s).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from platoon_ros.experiments.common import (
    Check,
    Outcome,
    fmt,
    linear_analysis,
    load,
    run_and_read,
    velocity_mean,
    velocity_std,
)
from platoon_ros.model.spec import Scenario

NAME = "ring_wave"
HUMAN, AUTOMATED = "ring_wave_idm", "ring_wave_follower_stopper"
QUICK_DURATION = 400.0  # s: the braking at 200 s and 200 s after it
KICK = (200.0, 230.0)  # s: the 30 s after vehicle 12 brakes to a stop (the disturbance in both files)
LATE = 300.0  # s: the late window starts here (the drivers' own wave has formed by about 250 s)
WAVE_STD = 1.0  # m/s: a pooled velocity std above this is a stop-and-go wave
STOPPED = 0.5  # m/s: a wave in which some vehicle drops below this is stop-and-go
DISSIPATED_STD = 0.1  # m/s: below this the flow is smooth
STERN_REDUCTION = 0.808  # Stern et al. 2018: velocity std down by up to 80.8 % with the AV in control


def scenarios(quick: bool) -> dict[str, Scenario]:
    extra = [f"simulation.duration={QUICK_DURATION}"] if quick else []
    return {n: load(n, extra) for n in (HUMAN, AUTOMATED)}


def run(out: Path, backend: str, quick: bool, progress: Any = print) -> Outcome:
    from platoon_ros.plots import research, runs

    sc = scenarios(quick)
    series = run_and_read(sc, out / "bags" / NAME, backend, progress)
    human, auto = series[HUMAN], series[AUTOMATED]
    duration = float(human.time[-1])
    start = LATE
    std_h, std_a = velocity_std(human, start), velocity_std(auto, start)
    kick_h, kick_a = velocity_std(human, *KICK), velocity_std(auto, *KICK)
    in_kick = (auto.time >= KICK[0] - 1e-9) & (auto.time <= KICK[1] + 1e-9)
    reduction = 1.0 - std_a / std_h if std_h > 0 else None
    win = human.time >= start - 1e-9
    lin = linear_analysis(sc[HUMAN], string=False)
    lin_fs = linear_analysis(sc[AUTOMATED], string=False)
    numbers = {
        "window_s": [start, duration],
        "velocity_std_mps": {"idm": std_h, "idm_with_follower_stopper": std_a},
        "kick_window_s": list(KICK),
        "kick_velocity_std_mps": {"idm": kick_h, "idm_with_follower_stopper": kick_a},
        "kick_min_velocity_mps": {"idm_with_follower_stopper": float(auto.velocity[in_kick].min())},
        "velocity_mean_mps": {
            "idm": velocity_mean(human, start),
            "idm_with_follower_stopper": velocity_mean(auto, start),
        },
        "min_velocity_mps": {
            "idm": float(human.velocity[win].min()),
            "idm_with_follower_stopper": float(auto.velocity[win].min()),
        },
        "reduction": reduction,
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
    fig_dir = out / "figures" / NAME
    figures = {
        "heatmap": research.headway_heatmaps(
            [(human, "22 IDM drivers"), (auto, "21 IDM drivers + 1 FollowerStopper (vehicle 1)")],
            fig_dir / "headway_heatmap",
            "Ring-road wave: headway of every vehicle over time",
        ),
        "space_time_idm": runs.space_time(human, fig_dir / "space_time_idm", "22 IDM drivers on a 230 m ring"),
        "space_time_fs": runs.space_time(auto, fig_dir / "space_time_follower_stopper", "with one FollowerStopper"),
    }
    wave = std_h > WAVE_STD and numbers["min_velocity_mps"]["idm"] < STOPPED
    checks = [
        Check(
            f"22 IDM drivers on the 230 m ring form a stop-and-go wave (pooled velocity std > {WAVE_STD:g} m/s "
            f"and some vehicle below {STOPPED:g} m/s, t >= {start:g} s)",
            wave,
        ),
        Check(
            f"with FollowerStopper the braking at {KICK[0]:g} s still starts a stop-and-go wave (pooled velocity "
            f"std > {WAVE_STD / 2:g} m/s and a vehicle below {STOPPED:g} m/s in [{KICK[0]:g}, {KICK[1]:g}] s)",
            kick_a > WAVE_STD / 2 and numbers["kick_min_velocity_mps"]["idm_with_follower_stopper"] < STOPPED,
        ),
        Check(
            f"one FollowerStopper vehicle dissipates it (pooled velocity std < {DISSIPATED_STD:g} m/s, "
            f"t >= {start:g} s)",
            std_a < DISSIPATED_STD,
        ),
    ]
    if lin.available:
        checks.append(
            Check(
                "the linearised IDM ring is unstable (it predicts the wave)",
                lin.analysis.verdict == "unstable",
            )
        )
    v_h, v_a = numbers["velocity_mean_mps"]["idm"], numbers["velocity_mean_mps"]["idm_with_follower_stopper"]
    disagreements = [
        "Stern et al. engaged the automated vehicle after the drivers' own wave had formed; a scenario "
        "cannot switch a vehicle's controller mid-run, so here it drives from t = 0 (no wave forms by itself) "
        f"and the wave it dissipates is the one vehicle 12's braking to a stop starts at {KICK[0]:g} s.",
        f"The reduction of the velocity std is {fmt(100 * reduction if reduction is not None else None, 1)} % "
        f"here against up to {100 * STERN_REDUCTION:.1f} % in the field: the model has no driver noise, "
        "so once the braking wave has been absorbed the controlled flow is steady.",
        f"The mean speed is {v_a:.2f} m/s with FollowerStopper against {v_h:.2f} m/s in the wave and "
        f"{numbers['linear_idm_ring']['equilibrium_velocity_mps'] if lin.available else float('nan'):.2f} m/s "
        "in the drivers' uniform flow: FollowerStopper cruises at v_des = 3 m/s, below that equilibrium, and "
        "so sets the speed of the whole ring (the field experiment chose v_des from the measured mean speed).",
    ]
    if not lin_fs.available:
        disagreements.append(
            f"The linear analysis has no equilibrium for the ring with FollowerStopper ({lin_fs.note}), yet the "
            f"simulation settles at {v_a:.3f} m/s: beyond dx_3 FollowerStopper commands v_des whatever its gap, so "
            "its equilibrium gap is not determined by its law (any gap above dx_3 will do) and the solver, which "
            "looks for each law's gap at a common speed, finds none; there is no linear prediction for that ring."
        )
    elif lin_fs.analysis.jacobian.kinks:
        disagreements.append(
            "In the ring with FollowerStopper, vehicle(s) "
            f"{', '.join(str(i + 1) for i in lin_fs.analysis.jacobian.kinks)} sit on a kink of their law: the "
            "linear numbers are for the average of the one-sided slopes."
        )
    md = [
        "Sugiyama et al. (2008) drove 22 cars on a 230 m ring: a stop-and-go wave formed without any "
        "bottleneck. Stern et al. (2018) showed that one automated car running FollowerStopper damps it; "
        f"they report the velocity standard deviation of all vehicles falling by up to {100 * STERN_REDUCTION:.1f} %. "
        "Here the drivers are IDM with T = 1 s (FLOW's ring benchmark); the automated car is vehicle 1.",
        "",
        f"In both runs vehicle 12 brakes at 1.5 m/s^2 for 2 s at t = {KICK[0]:g} s, to a stop.",
        "",
        f"| run | velocity std, [{KICK[0]:g}, {KICK[1]:g}] s [m/s] | velocity std, t >= {start:g} s [m/s] "
        f"| mean speed, t >= {start:g} s [m/s] | slowest vehicle, t >= {start:g} s [m/s] |",
        "|---|---|---|---|---|",
        f"| 22 IDM | {kick_h:.3f} | {std_h:.3f} | {v_h:.3f} | {numbers['min_velocity_mps']['idm']:.3f} |",
        f"| 21 IDM + FollowerStopper | {kick_a:.3f} | {std_a:.3f} | {v_a:.3f} | "
        f"{numbers['min_velocity_mps']['idm_with_follower_stopper']:.3f} |",
        "",
        f"Reduction of the late velocity std: **{fmt(100 * reduction if reduction is not None else None, 1)} %** "
        f"(field experiment: up to {100 * STERN_REDUCTION:.1f} %).",
        "",
    ]
    if lin.available:
        a = lin.analysis
        md += [
            f"Linear analysis of the IDM ring (`model.linear`): equilibrium speed {a.equilibrium.velocity:.3f} m/s, "
            f"largest real part {a.max_real:.4f} 1/s ({a.verdict}), one-step spectral radius "
            f"{fmt(a.spectral_radius, 6)} (growth {fmt(a.discrete_growth, 4)} 1/s).",
            "",
        ]
    else:
        md += [f"Linear analysis of the IDM ring: not available ({lin.note}).", ""]
    return Outcome(NAME, "Ring-road wave (Sugiyama 2008, Stern 2018)", numbers, figures, md, checks, disagreements)
