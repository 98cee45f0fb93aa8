"""ROS parameters from declarations: declared once, checked alike at start-up and at run time.

:class:`ParameterTable` turns a table of :class:`~trajectory_ik.core.declarations.Declaration`
into a node's parameters:

- users write values as they are used to: integers for doubles (``-p control_rate:=1000``,
  ``joint_weights: [1, 1, 2]``) are converted exactly, at start-up and through the parameter
  service;
- a value that cannot be used stops the node at start-up with one sentence naming the
  parameter, the value and what is expected (:class:`~trajectory_ik.core.errors.
  ParameterError`; the process exits 1), and is refused at run time with that sentence as the
  reason, the old value staying in force;
- every parameter reads back the value the node uses, defaults it resolved included
  (:meth:`ParameterTable.resolve`): ``ros2 param get /ik_controller joints`` lists the joints.

How: each parameter is first declared with dynamic typing, so that any override is taken
(rclpy would raise on an integer for a double), then checked, converted, undeclared and
declared again with its static type, range, description and read-only flag and the converted
value. Run-time sets pass a pre-set callback (conversion) and an on-set callback (checks).
"""
from __future__ import annotations

from typing import Callable, Dict, Optional

from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterUninitializedException
from rclpy.parameter import Parameter

from trajectory_ik.core.declarations import Declaration
from trajectory_ik.core.errors import ParameterError

#: ROS parameter types of the declaration kinds (dynamically typed: None).
PARAMETER_TYPES = {
    'bool': Parameter.Type.BOOL, 'int': Parameter.Type.INTEGER,
    'double': Parameter.Type.DOUBLE, 'string': Parameter.Type.STRING,
    'double[]': Parameter.Type.DOUBLE_ARRAY, 'string[]': Parameter.Type.STRING_ARRAY,
    'double or double[]': None,
}
#: Where a range has no end, the descriptor advertises this.
BIG = 1.0e9

#: A check across parameters or against the robot: (name -> value) -> error or None.
Check = Callable[[object], Optional[str]]


def descriptor_of(declaration: Declaration) -> ParameterDescriptor:
    """The ParameterDescriptor users see for a declaration (type, range, flags, words)."""
    descriptor = ParameterDescriptor(description=declaration.description,
                                     read_only=declaration.read_only)
    kind = PARAMETER_TYPES[declaration.kind]
    if kind is None:
        descriptor.dynamic_typing = True
    else:
        descriptor.type = kind.value
    constraints = []
    if declaration.choices:
        constraints.append('one of ' + ', '.join(declaration.choices))
    if declaration.per_joint:
        constraints.append('one value per joint' if declaration.kind == 'double[]'
                           else 'one value, or one per joint')
    descriptor.additional_constraints = '; '.join(constraints)
    if declaration.low is not None or declaration.high is not None:
        low = declaration.low if declaration.low is not None else -BIG
        high = declaration.high if declaration.high is not None else BIG
        if declaration.kind == 'int':
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                     step=0)]
        elif declaration.kind == 'double':
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(low), to_value=float(high), step=0.0)]
    return descriptor


class ParameterTable:
    """A node's declared parameters, their checks and the values in use.

    One table a node, declared in groups (:meth:`declare`): the robot's first, then those the
    robot decides. Its callbacks convert and check every set of its parameters.

    Args:
        node: the rclpy node.

    Attributes:
        table: the declarations by name.
        values: the values in use, by name (None for a parameter still unset).
        dof: joints of the robot (for per-joint arrays), once known.
        checks: further checks by parameter name (against the robot, say), value -> error.
    """

    def __init__(self, node):
        self._node = node
        self.table: Dict[str, Declaration] = {}
        self.values: dict = {}
        self.dof: Optional[int] = None
        self.checks: Dict[str, Check] = {}
        self._batch_check: Optional[Callable] = None
        self._listening = False

    # -- start-up ------------------------------------------------------------------------------

    def declare(self, table: Dict[str, Declaration], defaults: Optional[dict] = None, *,
                dof: Optional[int] = None, checks: Optional[Dict[str, Check]] = None,
                resolved_later: tuple = ()) -> dict:
        """Declare a group of parameters, taking the user's values; return their values in use.

        Args:
            table: declarations by name.
            defaults: defaults that replace the declared ones (resolved from the robot).
            dof: joints of the robot (for per-joint arrays), if known now.
            checks: further checks by parameter name (against the robot, say), value -> error.
            resolved_later: parameters whose value in use the node resolves after start-up
                (:meth:`resolve`); they become read-only only then.

        Raises:
            ParameterError: a value that cannot be used (one sentence).
        """
        node = self._node
        self.dof = self.dof if dof is None else dof
        self.checks.update(checks or {})
        for name, declaration in table.items():
            default = (defaults or {}).get(name, declaration.default_for(self.dof))
            node.declare_parameter(name, default,
                                   ParameterDescriptor(dynamic_typing=True))
            value = self._given(name)
            if value is not None:
                value = declaration.coerce(value)
                error = self._error(name, declaration, value)
                if error:
                    raise ParameterError(f"parameter '{name}' = {value!r}: {error}")
            self.values[name] = value
        self._redeclare({name: declaration for name, declaration in table.items()
                         if name not in resolved_later})
        # Only now the callbacks' (declaring calls them): the user's values were checked above.
        self.table.update(table)
        if not self._listening:
            self._listening = True
            node.add_pre_set_parameters_callback(self._convert)
            node.add_on_set_parameters_callback(self._on_set)
            node.add_post_set_parameters_callback(self._taken)
        return {name: self.values[name] for name in table}

    def resolve(self, values: dict) -> None:
        """Make parameters resolved later read back what the node uses (joints, frames...)."""
        for name, value in values.items():
            self.values[name] = value
        self._redeclare({name: self.table[name] for name in values})

    def _given(self, name: str):
        try:
            return self._node.get_parameter(name).value
        except ParameterUninitializedException:   # declared without a value, none given
            return None

    def _redeclare(self, table: Dict[str, Declaration]) -> None:
        node = self._node
        parameters = []
        for name, declaration in table.items():
            node.undeclare_parameter(name)
            value = self.values.get(name)
            kind = PARAMETER_TYPES[declaration.kind]
            if value is None:
                parameters.append((name, kind or Parameter.Type.DOUBLE_ARRAY,
                                   descriptor_of(declaration)))
            else:
                parameters.append((name, value, descriptor_of(declaration)))
        # Our own values, not the overrides again (those were read, checked and converted).
        node.declare_parameters('', parameters, ignore_override=True)

    # -- run time ------------------------------------------------------------------------------

    def error(self, name: str, value) -> Optional[str]:
        """Why ``value`` cannot be used for the table's ``name`` (one sentence), or None."""
        return self._error(name, self.table[name], value)

    def _error(self, name: str, declaration: Declaration, value) -> Optional[str]:
        error = declaration.check(value, self.dof)
        if error is None and name in self.checks:
            error = self.checks[name](value)
        return error

    def check_batch_with(self, check: Callable) -> None:
        """Also run ``check(values_after)`` on every set (checks across parameters)."""
        self._batch_check = check

    def _convert(self, parameters) -> list:
        return [self.converted(p) if p.name in self.table else p for p in parameters]

    def converted(self, parameter: Parameter) -> Parameter:
        """``parameter`` (of the table) with integers for a double converted exactly."""
        declaration = self.table[parameter.name]
        if ('double' in declaration.kind
                and parameter.type_ in (Parameter.Type.INTEGER, Parameter.Type.INTEGER_ARRAY)):
            return Parameter(parameter.name, value=declaration.coerce(parameter.value))
        return parameter

    def _on_set(self, parameters) -> SetParametersResult:
        after = dict(self.values)
        for parameter in parameters:
            if parameter.name not in self.table:
                continue
            if parameter.type_ == Parameter.Type.NOT_SET:
                return SetParametersResult(successful=False,
                                           reason=f'{parameter.name} cannot be unset')
            value = self.table[parameter.name].coerce(parameter.value)
            error = self.error(parameter.name, value)
            if error:
                return SetParametersResult(successful=False,
                                           reason=f'{parameter.name}: {error}')
            after[parameter.name] = value
        if self._batch_check is not None:
            error = self._batch_check(after)
            if error:
                return SetParametersResult(successful=False, reason=error)
        return SetParametersResult(successful=True)

    def _taken(self, parameters) -> None:
        for parameter in parameters:
            if parameter.name in self.table:
                self.values[parameter.name] = self.table[parameter.name].coerce(parameter.value)
