"""Property-based bad input: every malformed scenario and every wrong flag value is one line, exit 2.

Most examples run in-process through ``platoon_ros.cli.main`` with stderr captured (fast);
a handful go through the real ``.venv/bin/platoon`` as a user runs it.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import re
import tempfile
from pathlib import Path

import pytest
import yaml
from conftest import CONFIG, platoon_cli
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from platoon_ros import cli
from platoon_ros.model import faults as F

BASE = yaml.safe_load((CONFIG / "ring_povm.yaml").read_text())
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def run_cli(argv: list[str]) -> tuple[int, str]:
    """``platoon ARGV`` in this process: (exit status, stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code
    return code, err.getvalue()


def assert_one_line_naming(code: int, stderr: str, key: str) -> str:
    assert code == 2, stderr
    assert "Traceback" not in stderr, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    line = lines[0]
    assert re.search(rf"(^|[\s'\"(/]){re.escape(key)}([\s:=,'\")]|$)", line), f"{key!r} not named in {line!r}"
    return line


def run_scenario_text(text: str) -> tuple[int, str]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.yaml"
        path.write_text(text)
        return run_cli(["run", str(path), "--backend", "inprocess", "--out", str(Path(tmp) / "out")])


def with_value(path: tuple, value) -> dict:
    raw = yaml.safe_load(yaml.safe_dump(BASE))
    node = raw
    for p in path[:-1]:
        node = node.setdefault(p, {})
    node[path[-1]] = value
    return raw


def dotted(path: tuple) -> str:
    return ".".join(str(p) for p in path)


# --- values that are wrong for each kind of key -------------------------------------------

text = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12)
not_a_number = st.one_of(
    text.filter(lambda t: _not_yaml_number(t)),
    st.lists(st.integers(), max_size=3),
    st.dictionaries(st.sampled_from(["a", "b"]), st.integers(), min_size=1),
    st.booleans(),
)
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])
negative = st.floats(max_value=-1e-6, allow_nan=False, allow_infinity=False)
non_positive = st.one_of(negative, st.just(0.0), st.just(0))


def _not_yaml_number(t: str) -> bool:
    try:
        v = yaml.safe_load(yaml.safe_dump(t))
    except yaml.YAMLError:
        return True
    return not isinstance(v, (int, float)) or isinstance(v, bool)


def bad_positive():
    return st.one_of(not_a_number, non_finite, non_positive)


def bad_nonnegative():
    return st.one_of(not_a_number, non_finite, negative)


def bad_choice(valid):
    return st.one_of(text.filter(lambda t: t not in valid), st.integers(), st.lists(st.integers(), max_size=2))


def bad_whole(minimum):
    return st.one_of(
        not_a_number,
        st.integers(max_value=minimum - 1),
        st.floats(allow_nan=False, allow_infinity=False).filter(lambda f: f != int(f)),
        st.booleans(),
    )


LEAVES = {
    ("road", "type"): bad_choice(("ring", "open")),
    ("road", "length"): bad_positive(),
    ("vehicles", "count"): bad_whole(2),
    ("vehicles", "length"): bad_positive(),
    ("model", "type"): bad_choice(("ovm", "povm", "tovm", "fovm")),
    ("model", "a"): bad_nonnegative(),
    ("model", "b"): bad_nonnegative(),
    ("optimal_velocity", "type"): bad_choice(("cosine", "triangular", "tanh")),
    ("optimal_velocity", "h_min"): bad_positive(),
    ("optimal_velocity", "v_max"): bad_positive(),
    ("initial", "perturbation", "seed"): bad_whole(0),
    ("initial", "perturbation", "position"): st.one_of(
        not_a_number.filter(lambda v: not isinstance(v, list)),
        st.just([5.0, 0.0]),
        st.just([1.0]),
        st.just([math.nan, 1.0]),
    ),
    ("simulation", "dt"): bad_positive(),
    ("simulation", "duration"): st.one_of(bad_positive(), st.just(1e300)),
    ("simulation", "time_mode"): bad_choice(("lockstep", "realtime")),
    ("network", "leader", "delay"): bad_nonnegative(),
    ("network", "predecessor", "jitter"): bad_nonnegative(),
    ("network", "leader", "loss"): st.one_of(not_a_number, non_finite, negative, st.floats(1.0, 1e9)),
    ("network", "seed"): bad_whole(0),
    ("name",): st.one_of(st.just(""), st.integers(), st.lists(st.integers(), min_size=1)),
    ("description",): st.one_of(st.integers(), st.lists(st.integers(), min_size=1)),
    ("safety", "stale_after"): bad_positive(),
    ("safety", "max_speed"): bad_positive(),
    ("safety", "timeout_policy"): bad_choice(F.TIMEOUT_POLICIES),
    ("safety", "brake_deceleration"): bad_positive(),
}
# mappings whose value may be replaced by a scalar or a list (wrong nesting)
MAPPINGS = [
    ("road",),
    ("vehicles",),
    ("model",),
    ("optimal_velocity",),
    ("leader",),
    ("initial",),
    ("initial", "perturbation"),
    ("simulation",),
    ("network",),
    ("network", "leader"),
    ("safety",),
]


@FAST
@given(st.sampled_from(sorted(LEAVES)), st.data())
@example(("vehicles", "count"), None)
def test_bad_leaf_values_name_the_key(path, data):
    if data is None:  # the @example: a count of 1
        value = 1
    else:
        value = data.draw(LEAVES[path], label=dotted(path))
    code, err = run_scenario_text(yaml.safe_dump(with_value(path, value)))
    assert_one_line_naming(code, err, dotted(path))


@FAST
@given(
    st.sampled_from(MAPPINGS + [()]), st.text(st.characters(codec="ascii", categories=("Ll",)), min_size=1, max_size=8)
)
def test_unknown_keys_are_refused_at_every_level(path, key):
    raw = yaml.safe_load(yaml.safe_dump(BASE))
    node = raw
    for p in path:
        node = node.setdefault(p, {})
    known = set(node) | ({"type"} if path else set())
    known |= {
        "h_max",
        "h_min",
        "v_max",
        "length",
        "headway",
        "perturbation",
        "leader",
        "predecessor",
        "seed",
        "delay",
        "jitter",
        "loss",
        "disturbances",
        "faults",
        "description",
        "name",
        "safety",
        "stale_after",
        "max_speed",
        "future_tolerance",
        "timeout_policy",
        "brake_deceleration",
        "net",  # road keys of road.type sumo: refused elsewhere as "only for road.type sumo"
        "route",
        "lane",
        "lanes",
        "mix",  # vehicles.mix, and the top-level world: known keys whose value 1 is refused as a non-mapping
        "world",
        "dynamics",
        "count",
        "a",
        "b",
        "dt",
        "duration",
        "time_mode",
        "position",
        "velocity",
        "initial",
        "road",
        "vehicles",
        "model",
        "optimal_velocity",
        "simulation",
        "network",
    }
    assume(key not in known)
    node[key] = 1
    code, err = run_scenario_text(yaml.safe_dump(raw))
    line = assert_one_line_naming(code, err, dotted((*path, key)))
    assert "unknown key" in line


@FAST
@given(
    st.sampled_from(MAPPINGS),
    st.one_of(
        st.integers(),
        st.text(min_size=1, max_size=5).filter(_not_yaml_number),
        st.lists(st.integers(), min_size=1, max_size=3),
    ),
)
def test_wrong_nesting_names_the_mapping(path, value):
    code, err = run_scenario_text(yaml.safe_dump(with_value(path, value)))
    line = assert_one_line_naming(code, err, dotted(path))
    assert "mapping" in line


BROKEN = [
    "model: {type: povm\n",
    "road: [1, 2\n",
    "\tname: tab\n",
    'name: "unterminated\n',
    "a: b: c\n",
    "- item\n",
    "name: x\n  bad indent: 1\n",
    "{\n",
    "&a [*a\n",
    "? [\n",
]


@FAST
@given(st.sampled_from(BROKEN), st.integers(0, 20), st.booleans())
def test_broken_yaml_is_one_line(fragment, line_no, at_end):
    lines = (CONFIG / "ring_povm.yaml").read_text().splitlines(keepends=True)
    pos = len(lines) if at_end else min(line_no, len(lines))
    text = "".join(lines[:pos] + [fragment] + lines[pos:])
    try:
        loaded = yaml.safe_load(text)
        broken = False
    except yaml.YAMLError:
        broken = True
    code, err = run_scenario_text(text)
    if broken:
        line = assert_one_line_naming(code, err, "s.yaml'")
        assert "not valid YAML" in line
    else:  # still YAML, but not a scenario mapping (e.g. a list) or with a bad key
        assert loaded is not None
        assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


# --- faults ------------------------------------------------------------------------------


def _fault_base(kind: str) -> dict:
    base = {"kind": kind, "time": 10.0}
    if kind != "outage":
        base["vehicle"] = 3
    if kind == "outage":
        base["duration"] = 1.0
    if kind == "corrupt":
        base["value"] = "nan"
    if kind == "clock_skew":
        base["offset"] = 0.5
    return base


FAULT_BAD = {
    "kind": bad_choice(F.FAULT_KINDS),
    "time": st.one_of(not_a_number, non_finite, negative, st.floats(60.001, 1e9)),
    "vehicle": st.one_of(st.integers(max_value=0), st.integers(min_value=13), st.floats(1.5, 2.5), text, st.booleans()),
    "duration": bad_positive(),
    "probability": st.one_of(not_a_number, non_finite, non_positive, st.floats(1.0001, 1e9)),
    "value": bad_choice(F.CORRUPTIONS),
    "offset": st.one_of(not_a_number, non_finite, st.just(0.0)),
}
_FAULT_KEYS_FOR = {
    "kind": F.FAULT_KINDS,
    "time": F.FAULT_KINDS,
    "vehicle": F.FAULT_KINDS,
    "duration": ("outage", "drop", "duplicate", "reorder", "corrupt", "clock_skew"),
    "probability": ("drop",),
    "value": ("corrupt",),
    "offset": ("clock_skew",),
}


@settings(max_examples=80, deadline=None)
@given(st.sampled_from(sorted(FAULT_BAD)), st.data(), st.integers(0, 3))
def test_bad_fault_entries_name_their_index_and_key(key, data, position):
    kind = data.draw(st.sampled_from(_FAULT_KEYS_FOR[key]), label="kind")
    good = [_fault_base(k) for k in ("outage", "drop", "corrupt")][:position]
    bad = _fault_base(kind)
    bad[key] = data.draw(FAULT_BAD[key], label=key)
    raw = with_value(("faults",), good + [bad])
    code, err = run_scenario_text(yaml.safe_dump(raw))
    assert_one_line_naming(code, err, f"faults[{position}].{key}")


@FAST
@given(st.sampled_from(F.FAULT_KINDS), st.sampled_from(["kind", "time", "vehicle", "duration", "value", "offset"]))
def test_missing_fault_keys_are_named(kind, key):
    entry = _fault_base(kind)
    assume(
        key in entry
        and not (kind == "outage" and key == "vehicle")
        and key != "duration"
        or (key == "duration" and kind == "outage")
    )
    del entry[key]
    code, err = run_scenario_text(yaml.safe_dump(with_value(("faults",), [entry])))
    line = assert_one_line_naming(code, err, f"faults[0].{key}")
    assert "missing" in line


@FAST
@given(
    st.one_of(
        st.integers(),
        text.filter(_not_yaml_number),
        st.dictionaries(text, st.integers(), min_size=1),
        st.lists(st.one_of(st.integers(), text, st.lists(st.integers())), min_size=1, max_size=3),
    )
)
def test_faults_of_the_wrong_shape(value):
    code, err = run_scenario_text(yaml.safe_dump(with_value(("faults",), value)))
    assert_one_line_naming(code, err, "faults" if not isinstance(value, list) else "faults[0]")


def test_valid_faults_still_run(tmp_path):
    raw = with_value(("faults",), [_fault_base(k) for k in F.FAULT_KINDS])
    raw["simulation"]["duration"] = 12.0
    path = tmp_path / "ok.yaml"
    path.write_text(yaml.safe_dump(raw))
    code, err = run_cli(["run", str(path), "--backend", "inprocess", "--out", str(tmp_path / "out")])
    assert code == 0, err
    assert (tmp_path / "out" / "metadata.yaml").is_file()


# --- the real command, as a user runs it --------------------------------------------------


@pytest.mark.parametrize(
    "text_,key",
    [
        (yaml.safe_dump(with_value(("model", "a"), "fast")), "model.a"),
        (
            yaml.safe_dump(with_value(("faults",), [{"kind": "kill_vehicle", "time": 1.0, "vehicle": 99}])),
            "faults[0].vehicle",
        ),
        (yaml.safe_dump(with_value(("simulation",), [1, 2])), "simulation"),
        ("model: {type: povm\n", "not valid YAML"),
        (yaml.safe_dump(with_value(("safety", "timeout_policy"), "panic")), "safety.timeout_policy"),
    ],
)
def test_real_command_bad_scenarios(tmp_path, text_, key):
    path = tmp_path / "s.yaml"
    path.write_text(text_)
    proc = platoon_cli("run", str(path), "--backend", "inprocess", "--out", str(tmp_path / "out"), timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert key in line and line.startswith("platoon run: error:")
    assert not (tmp_path / "out").exists()


# --- every flag with a wrong value --------------------------------------------------------


def _value_actions():
    """(command path, option string, action) of every option that takes a value."""
    out = []

    def walk(parser, prefix):
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, sub in a.choices.items():
                    walk(sub, [*prefix, name])
            elif a.option_strings and a.nargs != 0:
                out.append((tuple(prefix), a.option_strings[-1], a))

    walk(cli.build_parser(), [])
    return out


VALUE_ACTIONS = _value_actions()
IDS = [f"{' '.join(c)} {o}" for c, o, _ in VALUE_ACTIONS]


REQUIRED_VALUE = [(c, o, a) for c, o, a in VALUE_ACTIONS if a.nargs != "?"]  # '?': the value is optional


@pytest.mark.parametrize(
    "command,option,action", REQUIRED_VALUE, ids=[f"{' '.join(c)} {o}" for c, o, _ in REQUIRED_VALUE]
)
def test_every_flag_without_its_value(command, option, action):
    code, err = run_cli([*command, option])
    line = assert_one_line_naming(code, err, option)
    assert "expected" in line and "argument" in line


TYPED = [(c, o, a) for c, o, a in VALUE_ACTIONS if a.choices or a.type not in (None, str)]
NUMERIC = {(c[0], o) for c, o, a in VALUE_ACTIONS if a.type not in (None, str)}


@pytest.mark.parametrize("command,option,action", TYPED, ids=[f"{' '.join(c)} {o}" for c, o, _ in TYPED])
def test_every_typed_flag_with_a_value_of_the_wrong_type(command, option, action):
    code, err = run_cli([*command, option, "not-a-valid-value"])
    line = assert_one_line_naming(code, err, option)
    assert "not-a-valid-value" in line


RUN = ["run", str(CONFIG / "ring_povm.yaml")]
ROS_RUN = RUN + ["--backend", "ros", "--out", "{out}"]
# Values of the right type but out of range, per numeric flag, with what the command needs besides.
# Commands that would start ROS if the value were accepted run as a subprocess (in_process False).
OUT_OF_RANGE = {
    ("run", "--vehicles-per-process"): (ROS_RUN, ["0", "-3"], True),
    ("run", "--domain-id"): (ROS_RUN, ["-1", "102", "100000"], True),
    ("run", "--step-timeout"): (ROS_RUN, ["0", "-1", "nan"], True),
    ("run", "--hold-start"): (ROS_RUN, ["-1", "nan"], True),
    ("run", "--wait-observers"): (ROS_RUN, ["-1", "-100"], True),
    ("run", "--foxglove"): (RUN + ["--out", "{out}"], ["70000", "-1"], True),
    ("run", "--foxglove-rate"): (RUN + ["--out", "{out}"], ["0", "-1", "nan"], True),
    ("run", "--foxglove-wait"): (RUN + ["--out", "{out}"], ["-1", "nan"], True),
    ("run", "--duration"): (RUN + ["--backend", "inprocess", "--out", "{out}"], ["0", "-1", "nan", "inf"], True),
    ("demo", "--sensitivity"): (["demo", "--out", "{out}"], ["0", "-1", "nan"], True),
    ("demo", "--domain-id"): (["demo", "--out", "{out}"], ["-1", "102", "500"], True),
    ("analyze", "--transient"): (["analyze", "{bag}"], ["-1", "nan", "inf"], True),
    ("analyze", "--epsilon"): (["analyze", "{bag}"], ["0", "-1", "nan"], True),
    ("analyze", "--vehicle"): (["analyze", "{bag}"], ["0", "13", "-1"], True),
    ("analyze", "--timeout"): (["analyze", "--live"], ["0", "-1", "nan"], False),
    ("analyze", "--domain-id"): (["analyze", "--live", "--timeout", "1"], ["-1", "500"], False),
    ("record", "--duration"): (["record", "--out", "{out}"], ["0", "-1", "nan"], False),
    ("record", "--flush-period"): (["record", "--out", "{out}", "--duration", "1"], ["0", "-1", "nan"], False),
    ("record", "--domain-id"): (["record", "--out", "{out}", "--duration", "1"], ["-1", "500"], False),
    ("replay", "--rate"): (["replay", "{bag}"], ["0", "-1", "nan"], False),
    ("replay", "--wait-subscribers"): (["replay", "{bag}"], ["-1"], False),
    ("replay", "--domain-id"): (["replay", "{bag}"], ["-1", "500"], False),
    ("record", "--max-bag-duration"): (["record", "--out", "{out}", "--duration", "1"], ["0", "-1", "nan"], False),
    ("record", "--max-bag-size"): (["record", "--out", "{out}", "--duration", "1"], ["0", "-1"], False),
    ("replay", "--clock"): (["replay", "{bag}"], ["0", "-1", "nan"], False),
    ("replay", "--start-offset"): (["replay", "{bag}"], ["-1", "nan"], False),
    ("host", "--lease"): (["host"], ["0", "-1", "601"], False),
    ("sweep", "--workers"): (
        ["sweep", str(CONFIG / "sweeps" / "safe_delay_povm.yaml"), "--out", "{out}"],
        ["0", "-1", "513"],
        True,
    ),
}


def test_every_numeric_flag_has_out_of_range_cases():
    assert NUMERIC <= set(OUT_OF_RANGE), f"add out-of-range cases for {sorted(NUMERIC - set(OUT_OF_RANGE))}"


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    from platoon_ros import bag, engine
    from platoon_ros.scenario import load_scenario

    out = tmp_path_factory.mktemp("bag") / "run"
    bag.write_run(engine.simulate(load_scenario(CONFIG / "ring_povm.yaml", ["simulation.duration=5"])), out)
    return out


@pytest.mark.parametrize("key", sorted(OUT_OF_RANGE), ids=lambda k: " ".join(k))
def test_numeric_flags_out_of_range(key, small_bag, tmp_path):
    from platoon_ros.ros import domain

    argv, values, in_process = OUT_OF_RANGE[key]
    for value in values:
        args = [a.format(out=tmp_path / "out", bag=small_bag) for a in argv] + [key[1], value]
        if in_process:
            code, err = run_cli(args)
        else:
            with domain.acquire() as lease:  # held while the tool may touch the domain
                env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(lease.domain_id)}
                proc = platoon_cli(*args, timeout=60, env=env)
            code, err = proc.returncode, proc.stderr
        assert_one_line_naming(code, err, key[1])
        assert not (tmp_path / "out").exists(), f"{key} {value} created --out"
