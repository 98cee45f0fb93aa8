"""The README's parameter tables, generated from the nodes' own declarations.

    python -m trajectory_ik.ros.parameter_docs            # print the tables
    python -m trajectory_ik.ros.parameter_docs --write README.md   # refresh them in place

A test fails when the README's tables and the declarations drift apart.
"""
from __future__ import annotations

import argparse
import re
import sys

from rclpy.parameter import Parameter

from trajectory_ik.ros.arm_sim import sim_specs
from trajectory_ik.ros.ik_controller import controller_specs
from trajectory_ik.ros.parameters import robot_specs

ARM7_DOF = 7
# Defaults that depend on the robot, in words.
DEFAULT_NOTES = {
    'initial_positions': 'ready pose of a bundled arm, else mid-range',
    'joint_weights': '[1.0 × n]',
}


def _default_text(name: str, spec) -> str:
    if name in DEFAULT_NOTES:
        return DEFAULT_NOTES[name]
    if isinstance(spec.default, Parameter.Type):
        return '(unset)'
    if isinstance(spec.default, bool):
        return str(spec.default).lower()
    if isinstance(spec.default, (list, tuple)):
        values = list(spec.default)
        if len(values) > 3 and len(set(values)) == 1:
            return f'[{values[0]!r} × n]'
        return '[' + ', '.join(f'{v:g}' if isinstance(v, float) else repr(v)
                               for v in values) + ']'
    if isinstance(spec.default, str):
        if '/' in spec.default:
            return 'the bundled 7-DOF arm'
        return f"'{spec.default}'" if spec.default else "''"
    return repr(spec.default)


def _type_text(spec) -> str:
    if isinstance(spec.default, Parameter.Type):
        return {Parameter.Type.STRING_ARRAY: 'string[]',
                Parameter.Type.DOUBLE_ARRAY: 'double[]'}[spec.default]
    value = spec.default
    if isinstance(value, bool):
        return 'bool'
    if isinstance(value, int):
        return 'int'
    if isinstance(value, float):
        return 'double'
    if isinstance(value, str):
        return 'string'
    return 'double[]' if all(isinstance(v, float) for v in value) else 'string[]'


def markdown_table(specs: dict) -> str:
    """One markdown table: name, type, default, changeable at run time, description."""
    rows = ['| parameter | type | default | run time | description |',
            '|---|---|---|---|---|']
    for name, spec in specs.items():
        description = spec.description.replace('|', '\\|')
        rows.append(f'| `{name}` | {_type_text(spec)} | {_default_text(name, spec)} | '
                    f"{'read-only' if spec.read_only else 'yes'} | {description} |")
    return '\n'.join(rows)


def tables() -> dict:
    """The README's tables by marker name."""
    return {
        'shared parameters': markdown_table(robot_specs()),
        'ik_controller parameters': markdown_table(controller_specs(ARM7_DOF)),
        'arm_sim parameters': markdown_table(sim_specs(ARM7_DOF, [0.0] * ARM7_DOF)),
    }


def _block(name: str, body: str) -> str:
    return f'<!-- BEGIN {name} -->\n{body}\n<!-- END {name} -->'


def refresh(text: str) -> str:
    """``text`` with every generated table block replaced by its current content."""
    for name, body in tables().items():
        pattern = re.compile(rf'<!-- BEGIN {re.escape(name)} -->.*?<!-- END {re.escape(name)} -->',
                             re.S)
        if not pattern.search(text):
            raise ValueError(f"no '<!-- BEGIN {name} -->' block in the text")
        text = pattern.sub(lambda _: _block(name, body), text)
    return text


def main(argv=None) -> None:
    """Print the tables, or refresh them in a file."""
    parser = argparse.ArgumentParser(description='README parameter tables')
    parser.add_argument('--write', metavar='FILE', help='refresh the tables in FILE')
    args = parser.parse_args(argv)
    if args.write:
        with open(args.write, encoding='utf-8') as handle:
            text = handle.read()
        with open(args.write, 'w', encoding='utf-8') as handle:
            handle.write(refresh(text))
        return
    for name, body in tables().items():
        print(_block(name, body) + '\n')


if __name__ == '__main__':
    sys.exit(main())
