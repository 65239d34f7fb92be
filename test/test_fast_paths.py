"""The scalar fast paths give the numpy path's bits.

A vehicle node evaluates V and its law on Python floats (``V.scalar``, ``model.vehicle.command``);
the engine on numpy arrays. The runtime's equality with the engine rests on these being the
same function to the last bit, so the properties below assert exact equality (NaN matching
NaN), over wide ranges of headways and parameters, for every OV type and every law.
``CosineOV.scalar`` uses ``math.cos`` only where it agrees with ``np.cos`` (checked at import,
``optimal_velocity._COS``), and ``TanhOV.scalar`` keeps ``np.tanh``, so exact equality is expected
on any machine, not only this one.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import paper_laws as control
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from platoon_ros import codec
from platoon_ros.model import optimal_velocity as ov
from platoon_ros.model import vehicle
from platoon_ros.model.optimal_velocity import CosineOV, TanhOV, TriangularOV
from platoon_ros.model.platoon import Platoon
from platoon_ros.model.spec import Leader

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
headway = st.one_of(
    finite,
    st.floats(min_value=-100.0, max_value=200.0),
    st.sampled_from([0.0, -0.0, math.inf, -math.inf, math.nan, 1e-300, -1e-300, 5e-324]),
)
positive = st.floats(min_value=1e-3, max_value=1e3, allow_nan=False, allow_infinity=False)
velocity = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False, allow_infinity=False)
sensitivity = st.floats(min_value=0.0, max_value=10.0, allow_nan=False, allow_infinity=False)


def same(a: float, b: float) -> bool:
    """Equal bits up to the sign of zero, NaN equal to NaN."""
    return (math.isnan(a) and math.isnan(b)) or a == b


@st.composite
def cosine(draw):
    h_min = draw(st.floats(min_value=-50.0, max_value=100.0))
    return CosineOV(h_min, h_min + draw(positive), draw(positive))


@st.composite
def triangular(draw):
    rho_c = draw(st.floats(min_value=1e-3, max_value=1.0))
    return TriangularOV(
        draw(positive),
        rho_c,
        rho_c + draw(st.floats(min_value=1e-3, max_value=2.0)),
        draw(st.floats(min_value=0.5, max_value=20.0)),
    )


@st.composite
def tanh(draw):
    return TanhOV(draw(positive), draw(st.floats(min_value=-50.0, max_value=100.0)), draw(positive))


any_ov = st.one_of(cosine(), triangular(), tanh())


@settings(max_examples=400, deadline=None)
@given(V=any_ov, hs=st.lists(headway, min_size=1, max_size=40))
def test_scalar_ov_equals_numpy_on_scalars_and_arrays(V, hs):
    whole = V(np.array(hs))  # the engine's way: one array
    for h, w in zip(hs, whole.tolist()):
        got = V.scalar(h)
        assert type(got) is float
        assert same(got, float(V(h))), (V, h)  # the old runtime's way: a 0-d array
        assert same(got, w), (V, h)


def test_cosine_scalar_over_its_whole_argument_range():
    """CosineOV's cosine only ever sees pi s with s in [0, 1]: a dense sweep of headways across
    [h_min, h_max] and beyond, against the array path."""
    V = CosineOV(7.0, 37.0, 20.0)
    hs = np.concatenate([np.linspace(0.0, 45.0, 200_001), np.random.default_rng(3).uniform(6.0, 38.0, 100_000)])
    got = np.array([V.scalar(h) for h in hs.tolist()])
    assert np.array_equal(got, V(hs))


def test_cos_choice_matches_numpy_here():
    x = np.random.default_rng(11).uniform(0.0, math.pi, 50_000)
    assert np.array_equal(np.array([ov._COS(t) for t in x.tolist()]), np.cos(x))


def _platoon(model: str, V, a: float, b: float, n: int, ring: bool) -> Platoon:
    return Platoon(
        model=model,
        a=a,
        b=b,
        count=n,
        vehicle_length=5.0,
        ring_length=20.0 * n if ring else None,
        V=V,
        dt=0.1,
        steps=100,
        leader=Leader("sinusoid", v0=15.0, amplitude=2.0, period=30.0),
    )


def _numpy_command(p: Platoon, i: int, step: int, x: float, v: float, inputs: dict, model: str) -> float:
    """``model.vehicle.command`` as it was before the fast path: the laws with numpy's V."""
    slow = Platoon(**{**p.__dict__, "V": _NumpyOnly(p.V)})
    return vehicle.command(slow, i, step, x, v, inputs, model=model)


class _NumpyOnly:
    """V whose ``scalar`` is numpy's path (a 0-d array), as before."""

    def __init__(self, V):
        self.V = V

    def scalar(self, h):
        return self.V(h)

    def __call__(self, h):
        return self.V(h)


@settings(max_examples=400, deadline=None)
@given(
    V=any_ov,
    model=st.sampled_from(control.MODELS),
    law=st.sampled_from([None, "ovm"]),
    n=st.integers(min_value=2, max_value=120),
    ring=st.booleans(),
    a=sensitivity,
    b=sensitivity,
    data=st.data(),
)
def test_vehicle_command_equals_numpy_laws(V, model, law, n, ring, a, b, data):
    p = _platoon(model, V, a, b, n, ring)
    i = data.draw(st.integers(min_value=1, max_value=n), label="vehicle")
    x = data.draw(st.floats(min_value=-1e4, max_value=1e4), label="x")
    v = data.draw(velocity, label="v")
    inputs = {k: data.draw(st.floats(min_value=-1e4, max_value=1e4), label=f"x{k}") for k in range(1, n + 1)}
    step = data.draw(st.integers(min_value=0, max_value=10_000), label="step")
    use = law or model
    got = vehicle.command(p, i, step, x, v, inputs, model=use)
    assert type(got) is float
    assert same(got, _numpy_command(p, i, step, x, v, inputs, use))


@settings(max_examples=200, deadline=None)
@given(V=any_ov, a=sensitivity, b=sensitivity, data=st.data())
def test_scalar_laws_equal_array_laws(V, a, b, data):
    """Each law on floats with ``V.scalar`` against the same law on arrays with numpy's V (the
    arithmetic the engine's equivalence test pins to the engine)."""
    k = 16
    col = st.lists(st.floats(min_value=-1e4, max_value=1e4), min_size=k, max_size=k)
    x, pred, lead, second = (data.draw(col, label=name) for name in ("x", "pred", "lead", "second"))
    v = data.draw(st.lists(velocity, min_size=k, max_size=k), label="v")
    to_leader = data.draw(st.lists(st.integers(min_value=1, max_value=200), min_size=k, max_size=k), label="n-i")
    X, P, L, S, Vel, T = map(np.array, (x, pred, lead, second, v, to_leader))
    for model in control.MODELS:
        arr = control.follower_acceleration(model, V, a, b, X, Vel, P, L, S, T)
        ring = control.ring_leader_acceleration(model, V, a, b, X, Vel, P, S)
        for j in range(k):
            got = control.follower_acceleration(
                model, V.scalar, a, b, x[j], v[j], pred[j], lead[j], second[j], to_leader[j]
            )
            assert same(got, float(arr[j])), (model, j)
            got = control.ring_leader_acceleration(model, V.scalar, a, b, x[j], v[j], pred[j], second[j])
            assert same(got, float(ring[j])), (model, j)


@pytest.mark.parametrize("model", control.MODELS)
def test_paper_scenarios_commands_bit_identical(model):
    """A realistic platoon (the ring scenarios' V), every vehicle, many states: exact bits."""
    rng = np.random.default_rng(5)
    for V in (CosineOV(7.0, 37.0, 20.0), TriangularOV(30.0, 0.13513513513513514, 0.7142857142857143, 5.0)):
        for ring in (True, False):
            p = _platoon(model, V, 1.6, 0.4, 12, ring)
            for _ in range(200):
                x0 = np.sort(rng.uniform(0, 240, 12)).tolist()
                inputs = dict(enumerate(x0, 1))
                for i in range(1, 13):
                    v = float(rng.uniform(0, 25))
                    assert same(
                        vehicle.command(p, i, 7, x0[i - 1], v, inputs, model=model),
                        _numpy_command(p, i, 7, x0[i - 1], v, inputs, model),
                    )


# ----- codec: the precomputed hand encoders give the bytes of the plain packing ----------------------------

u32 = st.integers(min_value=0, max_value=2**32 - 1)
anyfloat = st.floats(allow_nan=False)


def _reference_state(stamp_ns, vid, x, v, a, u, step) -> bytes:
    import struct

    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return struct.pack("<4siiIB3xI4xddddQ", b"\x00\x01\x00\x00", sec, nsec, 1, 0, vid, x, v, a, u, step)


def _reference_command(stamp_ns, vid, step, acc, mode: bytes) -> bytes:
    import struct

    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return (
        struct.pack("<4siiIB3xI4xQdI", b"\x00\x01\x00\x00", sec, nsec, 1, 0, vid, step, acc, len(mode) + 1)
        + mode
        + b"\x00"
    )


@settings(max_examples=300, deadline=None)
@given(
    stamp=st.integers(min_value=0, max_value=2**31 * 10**9 - 1),
    vid=u32,
    x=anyfloat,
    v=anyfloat,
    a=anyfloat,
    step=st.integers(min_value=0, max_value=2**64 - 1),
    mode=st.sampled_from([b"ovm", b"povm", b"tovm", b"fovm", b"brake", b""]),
)
def test_wire_encoders_bytes_unchanged(stamp, vid, x, v, a, step, mode):
    state, command = _reference_state(stamp, vid, x, v, a, -a, step), _reference_command(stamp, vid, step, a, mode)
    assert codec.encode_vehicle_state(stamp, vid, x, v, a, -a, step) == state
    assert codec.encode_command(stamp, vid, step, a, mode) == command
    # the total decoders (network input) read the very same bytes back, bit for bit
    got = codec.decode_vehicle_state(state)
    assert got[:2] == (stamp, vid) and got[6:] == (step, "")
    assert struct.pack("<dddd", *got[2:6]) == struct.pack("<dddd", x, v, a, -a)
    got = codec.decode_command(command)
    assert got[:3] == (stamp, vid, step) and got[4] == mode.decode()
    assert struct.pack("<d", got[3]) == struct.pack("<d", a)
