"""The paper's experiments as this reproduction names them: its figures (which runs, drawn how), its
printed Table 1 and the parameters its runs sweep."""

from __future__ import annotations

from dataclasses import dataclass

VELOCITY_VEHICLE = 6  # the paper's velocity profiles are of the 6th vehicle
EQUILIBRIUM_HEADWAY = 22.0  # the ring's L / N and the open road's equilibrium

# Table 1 as printed (P-OVM on the open road), keyed by (a, period).
PAPER_TABLE1 = {
    (1.2, 5): 0.5055,
    (1.2, 10): 0.8966,
    (1.2, 15): 1.1276,
    (1.2, 20): 1.3279,
    (2.4, 5): 0.4256,
    (2.4, 10): 0.7382,
    (2.4, 15): 0.9882,
    (2.4, 20): 1.2049,
}
PERIODS = (5, 10, 15, 20)
OPEN_A = (1.2, 2.4)
RING_A = ("0p4", "0p8", "1p6", "2p4")


@dataclass(frozen=True)
class FigureSpec:
    """One figure of the paper: which runs (scenario names), drawn how, with which panel labels."""

    id: str
    kind: str  # headway | velocity | ov | stability | space_time
    runs: tuple[str, ...]
    labels: tuple[str, ...]
    caption: str


def _ring_labels() -> tuple[str, ...]:
    return tuple(f"a = {a.replace('p', '.')}" for a in RING_A)


TOVM_PAIRS = ("a0p5_b0p1", "a0p1_b0p5", "a1p0_b0p2", "a0p6_b0p6")
TOVM_LABELS = ("(a, b) = (0.5, 0.1)", "(a, b) = (0.1, 0.5)", "(a, b) = (1, 0.2)", "(a, b) = (0.6, 0.6)")
ADD_RUNS = ("sim1_3_tovm_a0p8_b0p4", "sim1_3_fovm_a0p8_b0p4", "sim1_3_tovm_a0p2_b0p4", "sim1_3_fovm_a0p2_b0p4")
ADD_LABELS = (
    "T-OVM (a, b) = (0.8, 0.4)",
    "F-OVM (a, b) = (0.8, 0.4)",
    "T-OVM (a, b) = (0.2, 0.4)",
    "F-OVM (a, b) = (0.2, 0.4)",
)


def _open_runs(model: str, a: str) -> tuple[str, ...]:
    return tuple(f"open_{model}_a{a}_p{p}" for p in (20, 15, 10, 5))  # the paper's panel order


OPEN_LABELS = ("p = 20 s", "p = 15 s", "p = 10 s", "p = 5 s")

FIGURES = [
    FigureSpec(
        "f1",
        "ov",
        ("sim1_1_ovm_a0p8",),
        (),
        "Optimal velocity function (eq. ovf1, l = 5 m, v_max = 20 m/s) and its fundamental diagram",
    ),
    FigureSpec(
        "f2",
        "ov",
        ("open_ovm_a1p2_p10",),
        (),
        "Triangular optimal velocity function V_I (l = 5 m, v_max = 30 m/s) and its fundamental diagram",
    ),
    FigureSpec("s1", "stability", (), (), "Neutral stability lines of T-OVM for b/(a+b) = 0, 20, 40, 60, 80 %"),
    FigureSpec(
        "11",
        "headway",
        tuple(f"sim1_1_ovm_a{a}" for a in RING_A),
        _ring_labels(),
        "Headway profile of OVM, a = 0.4, 0.8, 1.6, 2.4",
    ),
    FigureSpec(
        "12",
        "headway",
        tuple(f"sim1_1_povm_a{a}" for a in RING_A),
        _ring_labels(),
        "Headway profile of P-OVM, a = 0.4, 0.8, 1.6, 2.4",
    ),
    FigureSpec(
        "13",
        "velocity",
        tuple(f"sim1_1_ovm_a{a}" for a in RING_A),
        _ring_labels(),
        "Velocity profile of the 6th vehicle, OVM",
    ),
    FigureSpec(
        "14",
        "velocity",
        tuple(f"sim1_1_povm_a{a}" for a in RING_A),
        _ring_labels(),
        "Velocity profile of the 6th vehicle, P-OVM",
    ),
    FigureSpec("21", "headway", tuple(f"sim1_2_tovm_{p}" for p in TOVM_PAIRS), TOVM_LABELS, "Headway profile of T-OVM"),
    FigureSpec(
        "22",
        "velocity",
        tuple(f"sim1_2_tovm_{p}" for p in TOVM_PAIRS),
        TOVM_LABELS,
        "Velocity profile of the 6th vehicle, T-OVM",
    ),
    FigureSpec("add1", "headway", ADD_RUNS, ADD_LABELS, "Headway profile of T-OVM and F-OVM"),
    FigureSpec("add2", "velocity", ADD_RUNS, ADD_LABELS, "Velocity profile of the 6th vehicle, T-OVM and F-OVM"),
    FigureSpec("31", "headway", _open_runs("ovm", "1p2"), OPEN_LABELS, "Open road: headway profile of OVM, a = 1.2"),
    FigureSpec("32", "headway", _open_runs("povm", "1p2"), OPEN_LABELS, "Open road: headway profile of P-OVM, a = 1.2"),
    FigureSpec("33", "headway", _open_runs("ovm", "2p4"), OPEN_LABELS, "Open road: headway profile of OVM, a = 2.4"),
    FigureSpec("34", "headway", _open_runs("povm", "2p4"), OPEN_LABELS, "Open road: headway profile of P-OVM, a = 2.4"),
    FigureSpec("st1", "space_time", ("sim1_1_ovm_a0p8",), (), "Space-time diagram (not in the paper): OVM, a = 0.8"),
    FigureSpec("st2", "space_time", ("sim1_1_povm_a0p8",), (), "Space-time diagram (not in the paper): P-OVM, a = 0.8"),
]
