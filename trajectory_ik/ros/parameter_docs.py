"""docs/parameters.md's tables, generated from the parameter declarations.

    python -m trajectory_ik.ros.parameter_docs                       # print the tables
    python -m trajectory_ik.ros.parameter_docs --write docs/parameters.md   # refresh in place

A test fails when the page and the declarations drift apart.
"""
from __future__ import annotations

import argparse
import re
import sys

from trajectory_ik.core.declarations import Declaration
from trajectory_ik.core.declarations import declarations
from trajectory_ik.core.declarations import PerJoint
from trajectory_ik.ros.arm_sim.parameters import ArmSimOptions
from trajectory_ik.ros.arm_view.node import ArmViewOptions
from trajectory_ik.ros.ik_controller.parameters import controller_declarations
from trajectory_ik.ros.robot_description import RobotDescription


def _default_text(declaration: Declaration) -> str:
    if declaration.default_text:
        return declaration.default_text
    value = declaration.default
    if value is None:
        return '(unset)'
    if isinstance(value, PerJoint):
        return f'[{value.value!r} × n]'
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(f'{v:g}' for v in value) + ']'
    if isinstance(value, str):
        return f"'{value}'"
    return repr(value)


def _range_text(declaration: Declaration) -> str:
    if declaration.choices:
        return ' \\| '.join(declaration.choices)
    low, high = declaration.low, declaration.high
    if low is None and high is None:
        return ''
    left = '' if low is None else f"{low:g} {'<' if declaration.strict_low else '≤'} "
    right = '' if high is None else f' ≤ {high:g}'
    return f'{left}x{right}'


def markdown_table(table: dict) -> str:
    """One markdown table: name, type, default, range, run time, description."""
    rows = ['| parameter | type | default | range | run time | description |',
            '|---|---|---|---|---|---|']
    for name, declaration in table.items():
        description = declaration.description.replace('|', '\\|')
        rows.append(f'| `{name}` | {declaration.kind} | {_default_text(declaration)} | '
                    f'{_range_text(declaration)} | '
                    f"{'read-only' if declaration.read_only else 'yes'} | {description} |")
    return '\n'.join(rows)


def tables() -> dict:
    """The page's tables by marker name."""
    return {
        'shared parameters': markdown_table(declarations(RobotDescription)),
        'ik_controller parameters': markdown_table(controller_declarations()),
        'arm_sim parameters': markdown_table(declarations(ArmSimOptions)),
        'arm_view parameters': markdown_table(declarations(ArmViewOptions)),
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
    parser = argparse.ArgumentParser(description='parameter tables')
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
