"""One error root: every exception class platoon_ros defines derives from ``PlatoonError``, bad
input from ``InputError``, and nothing in the package raises a bare built-in exception on purpose.

The classes are found at run time (every module imported with pkgutil, then every subclass of
BaseException whose module is in the package, nested definitions included) and cross-checked
against the class definitions in the source, so a module the walk missed fails the test.
"""

from __future__ import annotations

import ast
import builtins
import importlib
import pkgutil
from pathlib import Path

import platoon_ros
from platoon_ros.errors import InputError, PlatoonError

PACKAGE = Path(platoon_ros.__file__).resolve().parent

# Exception classes of the package that are not PlatoonErrors, and why. A stale entry fails the test.
NOT_PLATOON_ERRORS: set[str] = set()

# What the brief says each is: bad input (exit 2) or a failure that is not the input's fault (exit 1).
BAD_INPUT = {
    "platoon_ros.bag.errors.BagError",
    "platoon_ros.cli.UsageError",
    "platoon_ros.model.controllers.ControllerError",
    "platoon_ros.model.errors.ScenarioError",
    "platoon_ros.model.linear_solve.EquilibriumError",
    "platoon_ros.outdir.OutDirError",
    "platoon_ros.codec.reader.Malformed",
    "platoon_ros.ros.launch_options.LaunchError",
    "platoon_ros.ros.host_protocol.Refused",
    "platoon_ros.ros.hosts.HostsError",
    "platoon_ros.ros.vehicle_node.UsageError",
    "platoon_ros.sweep.predicate.PredicateError",
    "platoon_ros.sweep.spec.SweepError",
    "platoon_ros.untrusted._Limit",
    "platoon_ros.sumo.binaries.SumoMissing",
    "platoon_ros.sumo.binaries.NoDisplay",
    "platoon_ros.sumo.net.NetError",
}
FAILURES = {
    "platoon_ros.bag.errors.BagWriteFailed",
    "platoon_ros.foxglove_proxy.ProxyError",
    "platoon_ros.model.stability_terms.EquilibriumError",  # re-exported by model.stability
    "platoon_ros.msgdefs.MessageDefinitionError",
    "platoon_ros.paper.running.ExperimentFailed",
    "platoon_ros.ros.domain.DomainUnavailable",
    "platoon_ros.ros.hosts.HostUnavailable",
    "platoon_ros.ros.world.outcome.RunFailed",
    "platoon_ros.sumo.world.SumoFailed",
    "platoon_ros.sweep.driver.SweepFailed",
    # control flow (a stop signal), caught in the world's main; a PlatoonError all the same
    "platoon_ros.ros.world.outcome.Interrupted",
}

# `raise <built-in exception>` that stays, per (module file, exception name), and why.
BUILTIN_RAISES = {
    # raised and caught in the same function, which turns it into an OutDirError
    ("outdir.py", "ValueError"),
    ("outdir.py", "TypeError"),
    # SIGTERM during a sweep is handled as Ctrl-C (cli.main: "interrupted", exit 130; the cluster is closed)
    ("sweep/driver.py", "KeyboardInterrupt"),
    # a test's injected crash (PLATOON_TEST_WORLD_RAISE_AT_FLUSH): it stands for a bug, on purpose not a PlatoonError
    ("ros/world/recording.py", "ZeroDivisionError"),
    # the module __getattr__ protocol (PEP 562): an unknown attribute of the package must be an AttributeError
    ("__init__.py", "AttributeError"),
    ("sweep/__init__.py", "AttributeError"),
    ("ros/qos.py", "AttributeError"),
    # the Mapping protocol: an unknown controller name in the scenario's table of controllers must be a KeyError
    ("scenario/merge.py", "KeyError"),
    # KNOWN VIOLATION: model/controllers/ is another engineer's; Input's own checks should raise ControllerError
    ("model/controllers/base.py", "ValueError"),
    # KNOWN VIOLATION: ros/analysis_node.py is being rebuilt by another engineer; "no /world/... received" should
    # be a PlatoonError (commands/analyze.py catches RuntimeError today and exits 1)
    ("ros/analysis_node.py", "RuntimeError"),
}
ALWAYS_ALLOWED = {"NotImplementedError"}  # an abstract method, a case not defined yet


def package_exceptions() -> dict[str, type]:
    """Every exception class defined by a module of the package, by ``module.qualname``."""
    for m in pkgutil.walk_packages(platoon_ros.__path__, "platoon_ros."):
        importlib.import_module(m.name)
    seen: set[type] = set()
    todo = [BaseException]
    while todo:
        for sub in todo.pop().__subclasses__():
            if sub not in seen:
                seen.add(sub)
                todo.append(sub)
    return {
        f"{c.__module__}.{c.__qualname__}": c
        for c in seen
        if c.__module__ == "platoon_ros" or c.__module__.startswith("platoon_ros.")
    }


def _module_of(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def source_exception_classes() -> set[str]:
    """``module.Name`` of every top-level class in the source whose bases name an exception."""
    names = {
        n
        for n in dir(builtins)
        if isinstance(getattr(builtins, n), type) and issubclass(getattr(builtins, n), BaseException)
    }
    out = set()
    for f in PACKAGE.rglob("*.py"):
        for node in ast.parse(f.read_text()).body:
            if isinstance(node, ast.ClassDef):
                bases = {
                    b.id if isinstance(b, ast.Name) else b.attr
                    for b in node.bases
                    if isinstance(b, (ast.Name, ast.Attribute))
                }
                if bases & names or any(b.endswith(("Error", "Exception", "Failed")) for b in bases):
                    out.add(f"{_module_of(f)}.{node.name}")
    return out


def builtin_raises() -> list[tuple[str, str, int]]:
    """(file, exception, line) of every ``raise X`` / ``raise X(...)`` with X a built-in exception."""
    names = {
        n
        for n in dir(builtins)
        if isinstance(getattr(builtins, n), type) and issubclass(getattr(builtins, n), BaseException)
    }
    out = []
    for f in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Raise) and node.exc is not None:
                e = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
                if isinstance(e, ast.Name) and e.id in names:
                    out.append((f.relative_to(PACKAGE).as_posix(), e.id, node.lineno))
    return out


def test_every_exception_class_of_the_package_derives_from_platoon_error():
    found = package_exceptions()
    outside = sorted(name for name, cls in found.items() if not issubclass(cls, PlatoonError))
    assert outside == sorted(NOT_PLATOON_ERRORS)  # a new stray root fails; so does a stale allow-list entry


def test_the_walk_sees_every_exception_class_in_the_source():
    assert source_exception_classes() <= set(package_exceptions())


def test_bad_input_is_input_error_and_failures_are_not():
    found = package_exceptions()
    assert BAD_INPUT | FAILURES <= set(found)
    assert [n for n in sorted(BAD_INPUT) if not issubclass(found[n], InputError)] == []
    assert [
        n for n in sorted(FAILURES) if not issubclass(found[n], PlatoonError) or issubclass(found[n], InputError)
    ] == []
    # every PlatoonError of the package is classified above, so a new one has to say which it is
    classified = BAD_INPUT | FAILURES | {"platoon_ros.errors.PlatoonError", "platoon_ros.errors.InputError"}
    assert sorted(n for n, c in found.items() if issubclass(c, PlatoonError)) == sorted(classified)


def test_the_re_exported_classes_are_the_same_classes():
    """model/ defines ScenarioError and errors.py defines show; the old names still work."""
    from platoon_ros import errors, scenario, untrusted
    from platoon_ros.model import errors as model_errors
    from platoon_ros.model import linear, linear_equilibrium, spec

    assert scenario.ScenarioError is model_errors.ScenarioError
    assert scenario.steps_of is spec.steps_of
    assert untrusted.show is errors.show and untrusted.SHOW_CHARS == errors.SHOW_CHARS == 80
    assert linear.LinearModel is linear_equilibrium.LinearModel


def test_nothing_raises_a_bare_builtin_exception_on_purpose():
    raises = builtin_raises()
    stray = [r for r in raises if r[1] not in ALWAYS_ALLOWED and (r[0], r[1]) not in BUILTIN_RAISES]
    assert stray == []
    assert {(f, e) for f, e, _ in raises} >= BUILTIN_RAISES  # no stale entry


def test_platoon_errors_are_one_line():
    """``str(err)`` is one line for the classes the CLI prints (the CLI flattens it anyway)."""
    from platoon_ros.cli import _one_line

    assert _one_line(PlatoonError("a\nb\t c")) == "a b c"
    long = _one_line(InputError("x" * 10_000))
    assert len(long) == 640 and long.endswith("...")
