"""Parameter declarations: each setting's name, type, default, range and meaning, written once.

A settings dataclass declares its fields with :func:`setting`; everything else derives from
those declarations: the dataclass defaults, the ROS parameters of the nodes (with their
descriptors, ranges and run-time flag, see :mod:`trajectory_ik.ros.parameter_table`), the checks of
a new value (at start-up and at run time alike) and the parameter tables of the docs.

No ROS here: a declaration says what a value must be, in words a user reads
(:meth:`Declaration.check` returns one sentence or None).
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
from dataclasses import fields
import math
from typing import Any, Optional, Sequence

#: The value kinds a declaration can have, as the ROS parameter types they become.
KINDS = ('bool', 'int', 'double', 'string', 'double[]', 'string[]', 'double or double[]')


@dataclass(frozen=True)
class PerJoint:
    """A default of one value per controlled joint (known once the robot is loaded)."""

    value: float


#: The default of a parameter that is unset until the node resolves it (from the robot, or
#: from the first measurement).
UNSET = None


@dataclass(frozen=True)
class Declaration:
    """What one setting is: type, default, range, meaning, and whether it changes at run time.

    Attributes:
        kind: one of :data:`KINDS`.
        default: the default value, a :class:`PerJoint`, or :data:`UNSET`.
        description: one line for ``ros2 param describe`` and the docs, units in brackets.
        low, high: the numeric range (of every element, for arrays); None: unbounded.
        strict_low: the value must be > ``low`` (not ≥).
        choices: the allowed strings (kind ``string``).
        per_joint: an array with one value per controlled joint (or, for ``double or
            double[]``, one value for all joints or one per joint).
        length: an array of exactly this many values.
        read_only: fixed after start.
        default_text: the default in words, where it depends on the robot.
        name: the setting's name (filled in by :func:`declarations`).
    """

    kind: str
    default: Any
    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    strict_low: bool = False
    choices: tuple = ()
    per_joint: bool = False
    length: Optional[int] = None
    read_only: bool = False
    default_text: str = ''
    name: str = ''

    def default_for(self, dof: Optional[int]):
        """The default value for a robot of ``dof`` joints (a list for arrays; None: unset)."""
        if isinstance(self.default, PerJoint):
            return None if dof is None else [float(self.default.value)] * dof
        if isinstance(self.default, (list, tuple)):
            return list(self.default)
        return self.default

    def coerce(self, value):
        """``value`` in this declaration's type where that is exact: integers for doubles.

        Values that cannot be converted exactly are returned unchanged, for :meth:`check`
        to reject with a reason.
        """
        if isinstance(value, Sequence) and not isinstance(value, (str, bytes)):
            value = list(value)   # tuples, and the array.array rclpy hands over
            if self.kind in ('double[]', 'double or double[]') and all(map(_is_number, value)):
                return [float(v) for v in value]
            return value
        if self.kind in ('double', 'double or double[]') and _is_integer(value):
            return float(value)
        return value

    def check(self, value, dof: Optional[int] = None) -> Optional[str]:
        """Why ``value`` cannot be used (one sentence, without the name), or None if it can.

        Args:
            value: the value after :meth:`coerce`.
            dof: the number of controlled joints, for per-joint arrays.
        """
        kind = self.kind
        if kind == 'bool':
            return None if isinstance(value, bool) else f'expected true or false, got {value!r}'
        if kind == 'string':
            if self.choices and value not in self.choices:
                return f"expected one of {', '.join(self.choices)}, got {value!r}"
            return None if isinstance(value, str) else f'expected a string, got {value!r}'
        if kind == 'string[]':
            if not (isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)):
                return f'expected a list of strings, got {value!r}'
            return None
        if kind in ('int', 'double'):
            return self._check_number(value)
        if kind == 'double or double[]' and _is_number(value):
            return self._check_number(value)
        return self._check_array(value, dof)

    def _check_number(self, value) -> Optional[str]:
        if self.kind == 'int':
            if not _is_integer(value):
                return f'expected an integer, got {value!r}'
        elif not _is_number(value):
            return f'expected a number, got {value!r}'
        return self._check_range(value)

    def _check_range(self, value) -> Optional[str]:
        if not math.isfinite(value):
            return f'expected a finite number, got {value}'
        if self.low is not None and (value < self.low or (self.strict_low and value == self.low)):
            return f"expected a number {'>' if self.strict_low else '≥'} {self.low:g}, got {value}"
        if self.high is not None and value > self.high:
            return f'expected a number ≤ {self.high:g}, got {value}'
        return None

    def _check_array(self, value, dof: Optional[int]) -> Optional[str]:
        either = self.kind == 'double or double[]'
        what = 'one number or a list of numbers' if either else 'a list of numbers'
        if not isinstance(value, (list, tuple)) or not all(_is_number(v) for v in value):
            return f'expected {what}, got {value!r}'
        wanted = self.length if self.length is not None else (dof if self.per_joint else None)
        if wanted is not None and len(value) != wanted and not (either and len(value) == 1):
            per = ' (one per joint)' if self.per_joint else ''
            return f'expected {wanted} values{per}, got {len(value)}: {list(value)}'
        for element in value:
            error = self._check_range(element)
            if error:
                return f'{error} in {list(value)}'
        return None


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_integer(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def setting(default, description: str, *, kind: Optional[str] = None, **options):
    """A dataclass field declared as a setting; ``options`` are those of :class:`Declaration`.

    ``kind`` is inferred from a plain default (bool, int, float, str); give it for arrays and
    unset defaults.
    """
    if kind is None:
        kind = {bool: 'bool', int: 'int', float: 'double', str: 'string'}[type(default)]
    declaration = Declaration(kind=kind, default=default, description=description, **options)
    if isinstance(default, (list, PerJoint)):
        return field(default_factory=lambda: declaration.default_for(None),
                     metadata={'declaration': declaration})
    return field(default=default, metadata={'declaration': declaration})


def declarations(settings_class) -> dict:
    """The declarations of a settings dataclass, by name, in field order."""
    found = {}
    for item in fields(settings_class):
        declaration = item.metadata.get('declaration')
        if declaration is not None:
            found[item.name] = Declaration(**{**declaration.__dict__, 'name': item.name})
    return found


def merged(*groups: dict) -> dict:
    """Several declaration tables as one, refusing a name declared twice."""
    table: dict = {}
    for group in groups:
        twice = set(table) & set(group)
        if twice:
            raise ValueError(f'parameters declared twice: {sorted(twice)}')
        table.update(group)
    return table


def from_values(settings_class, values: dict, **extra):
    """An instance of ``settings_class`` from parameter values by name (extra fields given)."""
    names = {item.name for item in fields(settings_class)}
    return settings_class(**{name: value for name, value in values.items() if name in names},
                          **extra)
