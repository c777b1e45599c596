"""The catch's parameters: one schema (:data:`CATCH_SCHEMA`), shipped values in
``config/catch.yaml``, validated into :class:`CatchSettings` (no ROS).

The ``dmp`` node and the ``learner`` declare the same names (``catch.*``); ``learn(catch=...)``,
the Gymnasium environments and :class:`~ballcup_ros.task.catch.policy.CatchingPolicy` take a
mapping of them (with or without the ``catch.`` prefix), or ``"none"`` / ``"model"``.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Any, Mapping, Optional

from ballcup_ros.common import resources
from ballcup_ros.common.params import (
    Param, ParameterError, in_range, load_parameter_file, one_of, validate)

__all__ = ["CATCH_SCHEMA", "CATCH_MODES", "CatchSettings", "catch_settings", "catch_defaults", "NO_CATCH",
           "CATCH_RECORD", "settings_record", "settings_from_record"]

#: ``model``: the swing-up is the DMP, the catch model-based; ``none``: the DMP alone
CATCH_MODES = ("model", "none")


def _accelerations(x) -> Optional[str]:
    if len(x) < 1 or any(not 0.1 <= v <= 1000.0 for v in x):
        return "one value per joint, each in [0.1, 1000] rad/s^2"
    return None


#: every parameter of the catch (``config/catch.yaml``); units SI
CATCH_SCHEMA = [
    Param("catch.mode", str, "model: a model-based catch of the ball in flight after the DMP's "
          "swing-up; none: the DMP alone (open loop)", one_of(*CATCH_MODES)),
    Param("catch.dry_run", bool, "compute and record the correction, send the DMP's reference "
          "unchanged (a first run on a real arm)"),
    Param("catch.slack_margin", float, "m: the ball this much closer to the string's anchor than the "
          "string's length measured at rest is flying (the string slack)", in_range(0.001, 0.05)),
    Param("catch.apex_margin", float, "m: a hand-off needs the predicted apex this far above the rim",
          in_range(0.0, 0.5)),
    Param("catch.min_samples", int, "ball samples since the string went slack before the flight fit is "
          "used", in_range(3, 1000)),
    Param("catch.min_flight", float, "s of flight those samples must span", in_range(0.0, 1.0)),
    Param("catch.max_residual", float, "m: RMS residual of the ballistic fit above which the flight is "
          "not ballistic (the string still pulls): no hand-off", in_range(0.0005, 0.1)),
    Param("catch.max_crossing_std", float, "m: predicted crossing-point uncertainty (1 sigma) above "
          "which no correction is planned yet", in_range(0.001, 0.5)),
    Param("catch.aim_height", float, "m: the ball's centre is aimed through the rim centre this far "
          "above the rim plane (its radius: its lowest point on the rim plane)", in_range(0.0, 0.1)),
    Param("catch.max_drop", float, "m the cup may be lowered below the DMP's rim path", in_range(0.0, 0.3)),
    Param("catch.max_rise", float, "m the cup may be raised above the DMP's rim path", in_range(0.0, 0.3)),
    Param("catch.max_offset", float, "m: longest horizontal correction of the rim", in_range(0.0, 0.5)),
    Param("catch.arrive_early", float, "s: the correction comes to rest this long before the crossing",
          in_range(0.0, 0.2)),
    Param("catch.freeze_time", float, "s before the predicted crossing after which the correction is no "
          "longer re-planned", in_range(0.0, 0.3)),
    Param("catch.min_horizon", float, "s: a correction needs this long before it ends to be planned",
          in_range(0.004, 1.0)),
    Param("catch.max_acceleration", "float[]", "rad/s^2 per joint: the correction's joint accelerations "
          "stay within these (the URDF states none)", _accelerations),
    Param("catch.max_pose_age", float, "s: a newest ball sample this old during the flight is stale: the "
          "correction decays to the DMP's path", in_range(0.004, 1.0)),
    Param("catch.decay_time", float, "s over which a stale correction returns to the DMP's path",
          in_range(0.05, 2.0)),
    Param("catch.ik_damping", float, "damped least-squares lambda of the rim's inverse kinematics (m)",
          in_range(0.0, 1.0)),
]

_NAMES = [p.name for p in CATCH_SCHEMA]


@dataclass(frozen=True)
class CatchSettings:
    """The validated catch parameters (names without ``catch.``; see :data:`CATCH_SCHEMA`)."""

    mode: str
    dry_run: bool
    slack_margin: float
    apex_margin: float
    min_samples: int
    min_flight: float
    max_residual: float
    max_crossing_std: float
    aim_height: float
    max_drop: float
    max_rise: float
    max_offset: float
    arrive_early: float
    freeze_time: float
    min_horizon: float
    max_acceleration: tuple
    max_pose_age: float
    decay_time: float
    ik_damping: float

    @property
    def active(self) -> bool:
        """A catch runs (mode ``model``)."""
        return self.mode == "model"

    def as_parameters(self) -> dict[str, Any]:
        """``{"catch.<name>": value}``: what the nodes declare, the bag records."""
        return {f"catch.{k}": (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


def catch_defaults() -> dict[str, Any]:
    """The shipped values, flat with the ``catch.`` prefix (``config/catch.yaml``)."""
    return load_parameter_file(resources.config_path("catch.yaml"), "catch")


def catch_settings(spec: "CatchSettings | Mapping[str, Any] | str | None" = "model") -> CatchSettings:
    """Validated settings from ``spec``: a CatchSettings (as it is), ``"model"`` or None (the
    shipped ones), ``"none"`` (no catch), or a mapping of overrides of the shipped values, with
    or without the ``catch.`` prefix. Raises ParameterError naming a bad value."""
    if isinstance(spec, CatchSettings):
        return spec
    flat = catch_defaults()
    if isinstance(spec, str):
        if spec not in CATCH_MODES:
            raise ParameterError("catch", spec, f"one of {', '.join(CATCH_MODES)}, or a mapping of catch.* "
                                 "parameters")
        flat["catch.mode"] = spec
    elif spec is not None:
        if not isinstance(spec, Mapping):
            raise ParameterError("catch", spec, "'model', 'none' or a mapping of catch.* parameters")
        for key, value in spec.items():
            name = key if str(key).startswith("catch.") else f"catch.{key}"
            if name not in _NAMES:
                raise ParameterError(name, value, f"a catch parameter (one of {', '.join(_NAMES)})")
            flat[name] = value
    flat = validate(CATCH_SCHEMA, flat)
    values = {k[len("catch."):]: (tuple(v) if isinstance(v, list) else v) for k, v in flat.items()}
    return CatchSettings(**values)


#: no catch: the DMP alone, as before the catch existed
NO_CATCH = "none"
#: the name of the metadata record of a run's catch settings in its bag (a run without one: none)
CATCH_RECORD = "catch"


def settings_record(settings: CatchSettings) -> dict[str, str]:
    """The catch settings as a bag's metadata record: ``{"catch.<name>": JSON value}``."""
    return {name: json.dumps(value) for name, value in settings.as_parameters().items()}


def settings_from_record(record: "Mapping[str, str] | None") -> CatchSettings:
    """The settings of a :func:`settings_record` (None: a bag without one, ``catch: none``)."""
    if not record:
        return catch_settings(NO_CATCH)
    return catch_settings({k: json.loads(v) for k, v in record.items()})
