"""Parameter schema shared by the core, the in-process runner and the ROS nodes.

Every tunable number of the package is a field of a dataclass declared with :func:`param`. The field
carries its unit, a description, its admissible range and where its default comes from (``paper``,
``estimate``, ``derived`` or ``setting``). The ROS nodes declare one ROS parameter per field from this
metadata, and the in-process runner validates config files against it, so a name, a unit or a range
is written once.

Types follow ROS 2 parameter typing: ``float`` is a ROS double and refuses an integer value (as
rclpy does), ``int`` is a ROS integer, ``bool``, ``str``, ``tuple`` of floats is a double array and
``list`` of strings a string array.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

SOURCES = ('paper', 'estimate', 'derived', 'setting')


def param(default, unit: str, description: str, *, lo=None, hi=None, source: str = 'setting',
          choices: Iterable[str] | None = None, read_only: bool = False, lo_open: bool = False):
    """A dataclass field with the metadata a ROS parameter descriptor needs.

    ``lo``/``hi`` are inclusive bounds unless ``lo_open`` (then ``lo`` itself is refused, e.g. a mass
    must be > 0). ``source`` says where the default comes from; ``estimate`` defaults are labelled as
    such in the descriptor text and in the docs.
    """
    if source not in SOURCES:
        raise ValueError(f'unknown source {source!r}')
    meta = dict(unit=unit, description=description, lo=lo, hi=hi, source=source,
                choices=tuple(choices) if choices else None, read_only=read_only, lo_open=lo_open)
    if isinstance(default, (list, tuple)):
        return field(default_factory=lambda d=default: type(d)(d), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class ParamInfo:
    name: str
    type: type
    default: Any
    unit: str
    description: str
    lo: Any
    hi: Any
    source: str
    choices: tuple | None
    read_only: bool
    lo_open: bool

    def text(self) -> str:
        """Description line for a ROS ParameterDescriptor: meaning, unit and the default's source."""
        unit = f' [{self.unit}]' if self.unit else ''
        src = {'estimate': ' (default is an ESTIMATE)', 'paper': ' (default from the paper)',
               'derived': ' (default derived from other rig values)', 'setting': ''}[self.source]
        return f'{self.description}{unit}{src}'


def infos(cls) -> list[ParamInfo]:
    """The parameter schema of a params dataclass, in declaration order."""
    return list(_infos(cls))


@functools.cache
def _infos(cls) -> tuple[ParamInfo, ...]:
    # a dataclass's schema never changes: built once (Scenario.from_values asks ~60 times a
    # call, 85 % of its cost when a sweep builds a scenario per run)
    out = []
    hints = {f.name: f.type for f in dataclasses.fields(cls)}
    for f in dataclasses.fields(cls):
        m = f.metadata
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        t = _type_of(hints[f.name])
        out.append(ParamInfo(f.name, t, default, m['unit'], m['description'], m['lo'], m['hi'],
                             m['source'], m['choices'], m['read_only'], m['lo_open']))
    return tuple(out)


def _type_of(annotation) -> type:
    a = annotation if isinstance(annotation, str) else getattr(annotation, '__name__', str(annotation))
    a = a.replace(' ', '')
    if a.startswith('tuple'):
        return tuple
    if a.startswith('list'):
        return list
    return {'float': float, 'int': int, 'bool': bool, 'str': str}[a]


class ParamError(ValueError):
    """A parameter value or name that the schema refuses; the message names the parameter."""


def check_value(info: ParamInfo, value, where: str = '') -> Any:
    """Return ``value`` if it is admissible for ``info``, else raise :class:`ParamError` with a reason.

    The rules are those the ROS nodes apply in their on-set callbacks.
    """
    who = f'{where}.{info.name}' if where else info.name
    t = info.type
    if t is float:
        if isinstance(value, bool) or not isinstance(value, float):
            hint = ' (write it with a decimal point, e.g. 5.0 or 3.0e+8)' if isinstance(value, int) \
                and not isinstance(value, bool) else ''
            raise ParamError(f'{who}: expected a double, got {type(value).__name__} {value!r}{hint}')
        if not math.isfinite(value):
            raise ParamError(f'{who}: {value!r} is not a finite number')
        _check_range(info, value, who)
    elif t is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamError(f'{who}: expected an integer, got {type(value).__name__} {value!r}')
        _check_range(info, value, who)
    elif t is bool:
        if not isinstance(value, bool):
            raise ParamError(f'{who}: expected a bool (true/false), got {type(value).__name__} {value!r}')
    elif t is str:
        if not isinstance(value, str):
            raise ParamError(f'{who}: expected a string, got {type(value).__name__} {value!r}')
        if info.choices and value not in info.choices:
            raise ParamError(f'{who}: {value!r} is not one of {", ".join(info.choices)}')
    elif t is tuple:
        if not isinstance(value, (list, tuple)) or not all(
                isinstance(v, float) and not isinstance(v, bool) for v in value):
            raise ParamError(f'{who}: expected a list of doubles, got {value!r}')
        for v in value:
            if not math.isfinite(v):
                raise ParamError(f'{who}: {v!r} is not a finite number')
            _check_range(info, v, who)
        value = tuple(value)
    elif t is list:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ParamError(f'{who}: expected a list of strings, got {value!r}')
        value = list(value)
    return value


def _check_range(info: ParamInfo, value, who: str) -> None:
    unit = f' {info.unit}' if info.unit else ''
    if info.lo is not None:
        if info.lo_open and not value > info.lo:
            raise ParamError(f'{who}: {value!r}{unit} must be greater than {info.lo!r}{unit}')
        if not info.lo_open and value < info.lo:
            raise ParamError(f'{who}: {value!r}{unit} is below the minimum {info.lo!r}{unit}')
    if info.hi is not None and value > info.hi:
        raise ParamError(f'{who}: {value!r}{unit} is above the maximum {info.hi!r}{unit}')


def build(cls, values: Mapping[str, Any] | None = None, where: str = ''):
    """Make a ``cls`` from a mapping of parameter values, refusing unknown names and bad values."""
    values = dict(values or {})
    known = {i.name: i for i in infos(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ParamError(f'{where + ": " if where else ""}unknown parameter(s) {", ".join(unknown)}; '
                         f'known: {", ".join(known)}')
    checked = {k: check_value(known[k], v, where) for k, v in values.items()}
    obj = cls(**checked)
    post = getattr(obj, 'validate', None)
    if post is not None:
        post()
    return obj


def replace(obj, **changes):
    """A copy of a params dataclass with some values changed, each checked against the schema."""
    known = {i.name: i for i in infos(type(obj))}
    for k, v in changes.items():
        if k not in known:
            raise ParamError(f'unknown parameter {k}')
        changes[k] = check_value(known[k], v)
    new = dataclasses.replace(obj, **changes)
    post = getattr(new, 'validate', None)
    if post is not None:
        post()
    return new
