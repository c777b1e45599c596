"""Parameter schemas and validation, shared by the core and the nodes (no rclpy).

Every configurable value of the project is described once, here, by a :class:`Param`:
its dotted name (as ROS 2 flattens nested YAML), its type and what values are
allowed. Values come from the YAML parameter files in ``config/`` (ROS 2
``ros__parameters`` layout), optionally overridden. :func:`validate` checks a flat
mapping against a schema and raises :class:`ParameterError` naming the parameter,
the value and what is allowed - the nodes turn that into a clean non-zero exit
before they do anything.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping, Sequence

import yaml

from ballcup_ros.common import resources

__all__ = [
    "ParameterError", "Param", "validate", "flatten", "unflatten",
    "load_parameter_file", "load_defaults", "positive", "non_negative",
    "in_range", "one_of", "vector", "json_object",
]


class ParameterError(ValueError):
    """A parameter has a value that is not allowed.

    Attributes
    ----------
    name : str
        Dotted parameter name, e.g. ``string.length``.
    value : object
        The rejected value.
    allowed : str
        Human-readable description of the allowed values.
    """

    def __init__(self, name: str, value: Any, allowed: str):
        self.name, self.value, self.allowed = name, value, allowed
        super().__init__(f"parameter '{name}' = {value!r} is not allowed: expected {allowed}")


Check = Callable[[Any], "str | None"]   # returns None when fine, else what is allowed


@dataclass(frozen=True)
class Param:
    """One parameter: dotted name, expected kind, check and description.

    ``kind`` is one of ``float``, ``int``, ``bool``, ``str``, ``"float[]"``,
    ``"int[]"``, ``"str[]"``.
    """

    name: str
    kind: Any
    description: str
    check: Check | None = None

    def coerce(self, value: Any) -> Any:
        """Return ``value`` converted to this parameter's kind, or raise ParameterError."""
        k = self.kind
        try:
            if k is float:
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise TypeError
                out = float(value)
                if not math.isfinite(out):
                    raise ParameterError(self.name, value, "a finite number")
            elif k is int:
                if isinstance(value, bool) or not isinstance(value, int):
                    raise TypeError
                out = int(value)
            elif k is bool:
                if not isinstance(value, bool):
                    raise TypeError
                out = value
            elif k is str:
                if not isinstance(value, str):
                    raise TypeError
                out = value
            elif k in ("float[]", "int[]", "str[]"):
                if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
                    raise TypeError
                elem = Param(self.name, {"float[]": float, "int[]": int, "str[]": str}[k], "")
                out = [elem.coerce(v) for v in value]
            else:  # pragma: no cover - schema bug
                raise AssertionError(f"unknown kind {k!r}")
        except ParameterError:
            raise
        except TypeError:
            raise ParameterError(self.name, value, f"a value of type {self._kind_name()}") from None
        if self.check is not None:
            allowed = self.check(out)
            if allowed is not None:
                raise ParameterError(self.name, value, allowed)
        return out

    @property
    def bounds(self) -> tuple | None:
        """(low, high) of an :func:`in_range` check, else None."""
        return getattr(self.check, "bounds", None)

    @property
    def choices(self) -> tuple | None:
        """The allowed values of a :func:`one_of` check, else None."""
        return getattr(self.check, "choices", None)

    def constraints(self) -> str:
        """What is allowed, in words (the descriptor's ``additional_constraints``)."""
        if self.choices is not None:
            return "one of " + ", ".join(str(c) for c in self.choices)
        if self.bounds is not None:
            return f"in [{self.bounds[0]}, {self.bounds[1]}]"
        if self.check is not None and self.check.__name__ in ("positive", "non_negative"):
            return {"positive": "> 0", "non_negative": ">= 0"}[self.check.__name__]
        return ""

    def _kind_name(self) -> str:
        return self.kind if isinstance(self.kind, str) else self.kind.__name__


# -- checks ----------------------------------------------------------------------------

def positive(x) -> str | None:
    """Check: every number is > 0."""
    return None if all(v > 0 for v in _seq(x)) else "a value > 0"


def non_negative(x) -> str | None:
    """Check: every number is >= 0."""
    return None if all(v >= 0 for v in _seq(x)) else "a value >= 0"


def in_range(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> Check:
    """Check factory: every number lies in the interval between lo and hi."""
    lb, rb = "(" if lo_open else "[", ")" if hi_open else "]"

    def check(x):
        ok = all((v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
                 for v in _seq(x))
        return None if ok else f"a value in {lb}{lo}, {hi}{rb}"
    check.bounds = (lo, hi)             # read by the ROS parameter descriptors
    return check


def one_of(*choices: Any) -> Check:
    """Check factory: the value is one of ``choices``."""
    def check(x):
        return None if x in choices else "one of " + ", ".join(repr(c) for c in choices)
    check.choices = choices             # read by the ROS parameter descriptors
    return check


def json_object(example: str) -> Check:
    """Check factory: a string holding a JSON object, such as ``example``."""
    def check(text):
        try:
            value = json.loads(text)
        except (TypeError, ValueError):
            value = None
        return None if isinstance(value, dict) else f"a JSON object, e.g. '{example}'"
    return check


def vector(n: int, elem: Check | None = None) -> Check:
    """Check factory: a list of exactly ``n`` entries, each passing ``elem``."""
    def check(x):
        if len(x) != n:
            return f"a list of {n} values (got {len(x)})"
        if elem is not None:
            allowed = elem(x)
            if allowed is not None:
                return f"a list of {n} values, each {allowed}"
        return None
    return check


def _seq(x) -> Sequence:
    return x if isinstance(x, (list, tuple)) else [x]


# -- flat <-> nested ---------------------------------------------------------------------

def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested mappings to dotted names, as ROS 2 does with nested YAML."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Inverse of :func:`flatten`."""
    tree: dict[str, Any] = {}
    for name, value in flat.items():
        node = tree
        *parents, leaf = name.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return tree


# -- files and validation ------------------------------------------------------------------

def load_parameter_file(path, node: str) -> dict[str, Any]:
    """Read the flat parameters of ``node`` from a ROS 2 parameter YAML file.

    Accepts the ``node: {ros__parameters: {...}}`` layout (also under ``/**``).
    Raises ParameterError when the file is missing, unreadable or lacks the node.
    """
    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh) or {}
    except OSError as exc:
        raise ParameterError("params_file", str(path), f"a readable YAML file ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise ParameterError("params_file", str(path), f"valid YAML ({exc})") from None
    for key in (node, "/" + node, "/**"):
        section = doc.get(key) if isinstance(doc, dict) else None
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            return flatten(section["ros__parameters"])
    raise ParameterError("params_file", str(path), f"a section '{node}: ros__parameters:'")


def load_defaults(node: str) -> dict[str, Any]:
    """The shipped defaults of ``node``, from ``config/<node>.yaml`` in the package."""
    return load_parameter_file(resources.config_path(f"{node}.yaml"), node)


def validate(schema: Sequence[Param], values: Mapping[str, Any], *,
             allow_unknown: bool = False, moved: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Check ``values`` (flat, dotted names) against ``schema``.

    ``moved`` maps names that used to be parameters here to where they live now: such a name
    is refused with a message naming its new place.

    Returns
    -------
    dict
        Flat mapping name -> coerced value, one entry per schema parameter.

    Raises
    ------
    ParameterError
        For the first missing, unknown or invalid parameter.
    """
    known = {p.name: p for p in schema}
    for name in values:
        if moved and name in moved and name not in known:
            raise ParameterError(name, values[name], f"no value here: it moved to {moved[name]}")
    if not allow_unknown:
        for name in values:
            if name not in known:
                raise ParameterError(name, values[name], "a known parameter: " + ", ".join(sorted(known)))
    out = {}
    for p in schema:
        if p.name not in values:
            raise ParameterError(p.name, None, f"a value ({p.description})")
        out[p.name] = p.coerce(values[p.name])
    return out
