"""The model's own errors: ``model/`` raises these, never one from a layer above it."""

from __future__ import annotations

from platoon_ros.errors import InputError


class ScenarioError(InputError):
    """A scenario file, override or scenario mapping is invalid. ``str(err)`` is a one-line explanation.

    Defined here so that ``model/`` (fault plans, safety settings) can refuse a scenario;
    :mod:`platoon_ros.scenario` raises and re-exports this very class.
    """
