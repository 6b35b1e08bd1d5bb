# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The one parameter mechanism of every node: declare from specs, validate, change live.

A node lists its parameters as :class:`~wrist_fes.param_spec.ParamSpec` (subject-file
keys come from :data:`wrist_fes.storage.subject.SCHEMA`, so each default and range is
written once) and calls :func:`declare`, which

* checks each value given at start (``--params-file``, ``-p``) against its spec, so a
  bad value is refused with a message naming the parameter, the value and the range;
* declares the parameter statically typed with a ``ParameterDescriptor`` that carries
  the description (meaning, unit, allowed values, live or read-only),
  ``additional_constraints``, ``floating_point_range`` / ``integer_range`` (step 0)
  and ``read_only``: ``ros2 param describe`` shows the range, and rclpy itself refuses
  an out-of-range ``ros2 param set``, a set of a read-only parameter and a value of
  another type;
* returns :class:`NodeParams`, the typed values.

Types are strict, at start and at run time alike: a double parameter takes only a
double. rclpy (Humble, Jazzy and Kilted alike: ``Node._apply_descriptor``) refuses a
value of another type for a parameter declared without ``dynamic_typing``, so
``ros2 param set /angle_filter alpha 1`` (an integer) is refused and ``alpha`` stays a
double; write ``1.0``. A parameter declared with ``dynamic_typing=True`` would instead
take the integer and change its type, which is why no parameter here is dynamic.

:func:`on_set` installs the one run-time path: a change of a parameter that is not
live is refused; a live one is checked against its spec (also open range ends, which
``floating_point_range`` cannot express), handed to the node's ``apply`` (which may
refuse a combination by raising ConfigError), stored and logged.
"""

import array
from collections.abc import Callable, Iterable, Mapping
import sys
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from wrist_fes.errors import ConfigError
from wrist_fes.param_spec import by_name, ParamSpec

__all__ = ['declare', 'descriptor', 'NodeParams', 'on_set', 'ParamSpec', 'plain', 'refuse_given']

ROS_TYPES: dict[str, tuple[int, Parameter.Type]] = {
    'float': (ParameterType.PARAMETER_DOUBLE, Parameter.Type.DOUBLE),
    'int': (ParameterType.PARAMETER_INTEGER, Parameter.Type.INTEGER),
    'bool': (ParameterType.PARAMETER_BOOL, Parameter.Type.BOOL),
    'str': (ParameterType.PARAMETER_STRING, Parameter.Type.STRING),
    'float[]': (ParameterType.PARAMETER_DOUBLE_ARRAY, Parameter.Type.DOUBLE_ARRAY),
    'str[]': (ParameterType.PARAMETER_STRING_ARRAY, Parameter.Type.STRING_ARRAY),
}
KIND_WORDS = {'float': 'a floating-point number', 'int': 'an integer', 'bool': 'true or false',
              'str': 'a string', 'float[]': 'a list of floating-point numbers',
              'str[]': 'a list of strings'}
INT64_MIN, INT64_MAX = -(1 << 63), (1 << 63) - 1


def plain(value: Any) -> Any:
    """Return a parameter value with arrays as lists (rclpy gives array.array for some)."""
    return list(value) if isinstance(value, (array.array, tuple)) else value


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """
    Return the ROS descriptor of ``spec``: type, text, range (step 0), read-only.

    rclpy's ranges are closed; an open end is still shown (and refused by
    :func:`on_set`). A one-sided range gets the type's extreme as its other end.
    """
    ros_type, _ = ROS_TYPES[spec.kind]
    mode = 'live (ros2 param set)' if spec.live else 'read-only (restart to change)'
    text = f'{spec.doc}; {spec.allowed_text()}; {mode}'
    desc = ParameterDescriptor(name=spec.name, type=ros_type, description=text,
                               additional_constraints=spec.allowed_text(),
                               read_only=not spec.live)
    if spec.low is None and spec.high is None:
        return desc
    if spec.kind == 'float':
        desc.floating_point_range = [FloatingPointRange(
            from_value=-sys.float_info.max if spec.low is None else float(spec.low),
            to_value=sys.float_info.max if spec.high is None else float(spec.high), step=0.0)]
    elif spec.kind == 'int':
        desc.integer_range = [IntegerRange(
            from_value=INT64_MIN if spec.low is None else int(spec.low),
            to_value=INT64_MAX if spec.high is None else int(spec.high), step=0)]
    return desc


def _ros_type_ok(spec: ParamSpec, value: Any) -> bool:
    """Return True if ``value`` (as rclpy gives it) has the ROS type of ``spec``."""
    if spec.kind == 'float':
        return isinstance(value, float)
    if spec.kind == 'int':
        return isinstance(value, int) and not isinstance(value, bool)
    if spec.kind == 'bool':
        return isinstance(value, bool)
    if spec.kind == 'str':
        return isinstance(value, str)
    if not isinstance(value, (list, tuple, array.array)):
        return False
    item = float if spec.kind == 'float[]' else str
    return all(isinstance(v, item) for v in value)


def _type_error(spec: ParamSpec, value: Any, where: str) -> ConfigError:
    items = value if isinstance(value, list) else [value]
    whole = all(isinstance(v, int) and not isinstance(v, bool) for v in items)
    hint = (' (write whole numbers with a decimal point: 1.0, not 1)'
            if spec.kind.startswith('float') and whole else '')
    return ConfigError(f'{where}: parameter {spec.name}: {plain(value)!r} is not '
                       f'{KIND_WORDS[spec.kind]}{hint}; {spec.allowed_text()}')


class NodeParams:
    """The current, validated values of one node's parameters, typed by their specs."""

    def __init__(self, specs: Iterable[ParamSpec], values: Mapping[str, Any]) -> None:
        self.specs = by_name(specs)
        self._values = dict(values)

    def __getitem__(self, name: str) -> Any:
        """Return the value of parameter ``name`` (None for an unset optional one)."""
        return self._values[name]

    def __contains__(self, name: object) -> bool:
        """Return True if ``name`` is one of the node's parameters."""
        return name in self._values

    def number(self, name: str) -> float:
        """Return a 'float' parameter."""
        return float(self._typed(name, 'float'))

    def integer(self, name: str) -> int:
        """Return an 'int' parameter."""
        return int(self._typed(name, 'int'))

    def flag(self, name: str) -> bool:
        """Return a 'bool' parameter."""
        return bool(self._typed(name, 'bool'))

    def text(self, name: str) -> str:
        """Return a 'str' parameter."""
        return str(self._typed(name, 'str'))

    def numbers(self, name: str) -> list[float]:
        """Return a 'float[]' parameter."""
        return [float(v) for v in self._typed(name, 'float[]')]

    def texts(self, name: str) -> list[str]:
        """Return a 'str[]' parameter."""
        return [str(v) for v in self._typed(name, 'str[]')]

    def as_dict(self) -> dict[str, Any]:
        """Return a copy of all values by name."""
        return dict(self._values)

    def changed(self, changes: Mapping[str, Any]) -> 'NodeParams':
        """Return a copy with ``changes`` applied (values already checked)."""
        return NodeParams(self.specs.values(), {**self._values, **changes})

    def update(self, changes: Mapping[str, Any]) -> None:
        """Store accepted changes."""
        self._values.update(changes)

    def _typed(self, name: str, kind: str) -> Any:
        spec = self.specs[name]
        if spec.kind != kind:
            raise TypeError(f'parameter {name} is {spec.kind}, not {kind}')
        return self._values[name]


def _declare_one(node: Node, spec: ParamSpec, where: str) -> Any:
    # First declared dynamically typed, only to read what was given at start whatever
    # its type; then checked here (our message names the value, the range and the unit)
    # and declared again, statically typed with the full descriptor.
    given = plain(node.declare_parameter(
        spec.name, spec.default, ParameterDescriptor(dynamic_typing=True)).value)
    node.undeclare_parameter(spec.name)
    _, ros_type = ROS_TYPES[spec.kind]
    if given is None:
        if spec.required:
            raise ConfigError(f'{where}: required parameter {spec.name} is missing ({spec.doc}; '
                              f'{spec.allowed_text()})')
        node.declare_parameter(spec.name, ros_type, descriptor(spec), ignore_override=True)
        return None
    if not _ros_type_ok(spec, given):
        raise _type_error(spec, given, where)
    value = spec.check(given, where)
    try:
        node.declare_parameter(spec.name, value, descriptor(spec), ignore_override=True)
    except ParameterException as err:  # the descriptor refused a value the spec allowed
        raise ConfigError(f'{where}: parameter {spec.name}={value!r}: {err}') from err
    return value


def declare(node: Node, specs: Iterable[ParamSpec], where: str = '') -> NodeParams:
    """
    Declare every spec as a parameter of ``node``; return the values.

    :param where: prefix of error messages (default: '<node name> parameters').
    :raises ConfigError: for the first missing, mistyped or out-of-range value.
    """
    specs = tuple(specs)
    where = where or f'{node.get_name()} parameters'
    values = {spec.name: _declare_one(node, spec, where) for spec in specs}
    return NodeParams(specs, values)


def refuse_given(node: Node, names: Mapping[str, str], where: str = '') -> None:
    """
    Refuse to start if a parameter that is not this node's any more was given.

    ``names`` maps each such name to the parameter that now holds its setting; a
    value given for it (``-p``, a params file) would be a second source for one
    setting, so it is an error, not ignored. Nothing stays declared.

    :raises ConfigError: naming the given parameter, its value and the one to use.
    """
    where = where or f'{node.get_name()} parameters'
    for old, new in names.items():
        given = plain(node.declare_parameter(
            old, None, ParameterDescriptor(dynamic_typing=True)).value)
        node.undeclare_parameter(old)
        if given is not None:
            raise ConfigError(f'{where}: {old}={given!r} was given, but this setting comes '
                              f'from {new} only (the subject file): two sources for one '
                              f'setting are refused; remove {old}')


Apply = Callable[[dict[str, Any], NodeParams], None]


def on_set(node: Node, params: NodeParams, apply: Apply | None = None) -> None:
    """
    Install the run-time change path of ``params`` on ``node``.

    For each change set: a parameter that is not live -> refused; else each value is
    checked against its spec, ``apply(checked, candidate)`` is called (it applies the
    change, or raises ConfigError to refuse it), the values are stored and the change
    is logged at INFO. Changes to parameters not in ``params`` pass untouched.
    """
    def callback(parameters: list[Parameter]) -> SetParametersResult:
        changes = {p.name: plain(p.value) for p in parameters if p.name in params.specs}
        if not changes:
            return SetParametersResult(successful=True)
        frozen = sorted(n for n in changes if not params.specs[n].live)
        if frozen:
            return SetParametersResult(successful=False, reason=(
                f'{", ".join(frozen)}: read-only; restart the node to change'))
        try:
            checked = {n: params.specs[n].check(v, 'parameter set') for n, v in changes.items()}
            if apply is not None:
                apply(checked, params.changed(checked))
        except (ConfigError, TypeError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        params.update(checked)
        node.get_logger().info(f'parameters changed: {checked}')
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)
