"""The in-process engine: vehicle-steps per second for one run and for a vectorised sweep."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

PAPER = Path(__file__).resolve().parent.parent / "config" / "paper"
SWEEP_FILES = {  # one scenario per law; the sweep varies a (and keeps the file's b)
    "povm": "sim1_1_povm_a0p8.yaml",
    "ovm": "sim1_1_ovm_a0p8.yaml",
    "tovm": "sim1_2_tovm_a0p5_b0p1.yaml",
    "fovm": "sim1_3_fovm_a0p2_b0p4.yaml",
}


def vehicle_steps_per_s(scenario: dict, runs: int, repeats: int) -> tuple[list[float], int, list[float]]:
    """Rates of ``repeats`` timed calls of ``engine.simulate`` (after one untimed warm-up): per
    wall-clock second, and per CPU second of this process (less sensitive to a loaded machine)."""
    from platoon_ros.engine import simulate

    a = np.linspace(0.4, 2.4, runs) if runs > 1 else None
    simulate(scenario, a=a)  # warm-up: first-touch page faults of the VM, imports, caches
    rates, cpu_rates = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        r = simulate(scenario, a=a)
        elapsed, cpu = time.perf_counter() - t, time.process_time() - c
        steps = r.position.shape[0] - 1
        work = r.position.shape[1] * r.position.shape[2] * steps
        rates.append(work / elapsed)
        cpu_rates.append(work / max(cpu, 1e-9))
        del r
    return rates, steps, cpu_rates


def load(name: str, steps: int):
    from platoon_ros.scenario import load_scenario

    return load_scenario(PAPER / name, [f"simulation.duration={steps * 0.1:.1f}"])
