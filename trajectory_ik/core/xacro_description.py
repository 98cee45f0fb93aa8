"""Robot descriptions written in xacro, expanded to URDF with the ``xacro`` package (PyPI).

Real descriptions come as ``.xacro`` or ``.urdf.xacro`` files built from macros, with
arguments (``name:=value``, as ``xacro`` takes them on its command line). :func:`expand_xacro`
runs xacro on such a file, with ``$(find pkg)`` resolved the way ``package://`` is
(:mod:`.resources`: the ament index, and this package's own files wherever they are), and turns
xacro's errors (printed over several lines, with the file stack on stderr) into one sentence:
the file, the line where the offending text is, and what is wrong.
"""
from __future__ import annotations

import contextlib
import io
import os
import re
from typing import Dict, Iterator, List, Optional, Sequence
import xml.parsers.expat

import xacro
from xacro import substitution_args

from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.resources import package_share_directory

#: File names taken for xacro.
XACRO_SUFFIXES = ('.xacro',)


def is_xacro(path: str) -> bool:
    """Whether ``path`` names a xacro file (``.xacro``, ``.urdf.xacro``)."""
    return path.endswith(XACRO_SUFFIXES)


def parse_arguments(arguments: Sequence[str]) -> Dict[str, str]:
    """``['name:=value', ...]`` as a dict.

    Raises:
        RobotModelError: for an entry that is not ``name:=value`` (one sentence).
    """
    mappings: Dict[str, str] = {}
    for argument in arguments:
        name, separator, value = argument.partition(':=')
        if not separator or not name.strip():
            raise RobotModelError(f"xacro argument '{argument}' is not of the form name:=value")
        mappings[name.strip()] = value
    return mappings


def _find_package(package: str) -> str:
    share = package_share_directory(package)
    if share is None:
        raise substitution_args.SubstitutionException(
            f"$(find {package}): package '{package}' is not in the ament index (is its "
            'workspace sourced, so that it is on AMENT_PREFIX_PATH?)')
    return share


@contextlib.contextmanager
def _package_lookup() -> Iterator[None]:
    """Let xacro's ``$(find pkg)`` use :func:`.resources.package_share_directory` meanwhile.

    (xacro asks ament_index_python itself, which does not know this package in a source
    checkout; it has no hook for that but its module function.)
    """
    original = substitution_args._eval_find
    substitution_args._eval_find = _find_package
    try:
        yield
    finally:
        substitution_args._eval_find = original


def _line_of(snippet: str, files: Sequence[str]) -> Optional[tuple]:
    """``(file, line)`` of the first occurrence of ``snippet`` in ``files``, or None."""
    for path in files:
        try:
            with open(path, encoding='utf-8') as handle:
                for number, line in enumerate(handle, start=1):
                    if snippet in line:
                        return path, number
        except (OSError, UnicodeDecodeError):
            continue
    return None


def _snippets(exc: BaseException) -> List[str]:
    """Text of the source that an error message points at, most specific first."""
    text = str(exc)
    found = [f'${{{expression}}}' for expression in
             re.findall(r"when evaluating expression '([^']*)'", text)]
    found += [f'$(arg {name}' for name in re.findall(r'Undefined substitution argument (\S+)',
                                                     text)]
    found += [f'$(find {name})' for name in re.findall(r'\$\(find (\S+?)\)', text)]
    found += [f'<{name}' for name in re.findall(r'unknown macro name: (\S+)', text)]
    return found


def _what(exc: BaseException) -> str:
    """What is wrong, in one line, from a xacro exception."""
    inner = getattr(exc, 'exc', None)
    if isinstance(inner, substitution_args.SubstitutionException) and not isinstance(
            inner, substitution_args.ArgException):
        text = str(inner)
    else:
        text = str(exc)
    return ' '.join(text.split()).rstrip('.')


def _where(exc: BaseException, path: str) -> str:
    """', in <file>, line <n>' (and the macro) for an error, as far as it can be told."""
    files = [f for f in (xacro.filestack or []) if f][::-1]
    macro = ''
    if xacro.macrostack:
        definition = xacro.macrostack[-1]
        macro = f", in macro '{definition.body.getAttribute('name')}'"
        history = definition.history[-1] if definition.history else []
        files = [f for f in history if f][::-1] + files
    files = files or [path]
    if isinstance(exc, xml.parsers.expat.ExpatError):
        return f' ({files[0]}, line {exc.lineno})'
    searches = [(snippet, files) for snippet in _snippets(exc)]
    if xacro.macrostack and 'arameter' in str(exc):   # a call's parameters: the call's line
        name = xacro.macrostack[-1].body.getAttribute('name')
        searches.append((f'<xacro:{name}', [f for f in (xacro.filestack or []) if f][::-1]))
    for snippet, where in searches:
        found = _line_of(snippet, where)
        if found:
            return f' ({found[0]}, line {found[1]}{macro})'
    return f' ({files[0]}{macro})'


def expand_xacro(path: str, arguments: Sequence[str] = ()) -> str:
    """The URDF text of the xacro file ``path`` with ``arguments`` (``name:=value``).

    Raises:
        RobotModelError: one sentence: the file, the line (where it can be told) and what is
            wrong (an undefined property or argument, an unknown macro, malformed XML, a
            package not in the ament index...).
    """
    mappings = parse_arguments(arguments)
    path = os.path.abspath(os.path.expanduser(path))
    # xacro prints warnings and the file stack of an error to stderr: kept out of the log.
    with _package_lookup(), contextlib.redirect_stderr(io.StringIO()):
        try:
            document = xacro.process_file(path, mappings=dict(mappings))
        except Exception as exc:  # xacro raises many types; each means "cannot expand"
            raise RobotModelError(f'xacro cannot expand {path}: {_what(exc)}'
                                  f'{_where(exc, path)}') from None
    return document.toprettyxml(indent='  ')
