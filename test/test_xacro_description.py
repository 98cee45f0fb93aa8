"""xacro descriptions: arguments, $(find) through the ament index, mistakes in one sentence.

Each mistake is told with the file and the line of the offending text.
"""
import os

import numpy as np
import pytest

from trajectory_ik.core import RobotModel
from trajectory_ik.core import RobotModelError
from trajectory_ik.core.resources import own_share_directory
from trajectory_ik.core.xacro_description import expand_xacro
from trajectory_ik.core.xacro_description import is_xacro
from trajectory_ik.core.xacro_description import parse_arguments

DUAL_ARM = os.path.join(own_share_directory(), 'urdf', 'dual_arm.urdf.xacro')
HEADER = '<?xml version="1.0"?>\n<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro">\n'


def write(tmp_path, name, body):
    path = tmp_path / name
    path.write_text(HEADER + body + '</robot>\n')
    return str(path)


def test_the_bundled_macro_arm_changes_with_its_argument():
    left = [f'left_joint_a{i}' for i in range(1, 8)]
    hands = {}
    for length in (0.4, 0.55):
        model = RobotModel(expand_xacro(DUAL_ARM, [f'forearm_length:={length}']),
                           tip_frame='left_tool0', joints=left)
        hands[length] = model.forward_kinematics(np.zeros(7)).translation   # arm straight up
    np.testing.assert_allclose(hands[0.55] - hands[0.4], [0.0, 0.0, 0.15], atol=1e-12)
    default = RobotModel(expand_xacro(DUAL_ARM), tip_frame='left_tool0', joints=left)
    np.testing.assert_allclose(default.forward_kinematics(np.zeros(7)).translation, hands[0.4])


def test_find_resolves_this_package_and_includes_resolve_relative_to_the_file(tmp_path):
    path = write(tmp_path, 'on_a_post.urdf.xacro',
                 '  <xacro:include filename="$(find trajectory_ik)/urdf/arm7_macro.xacro"/>\n'
                 '  <link name="post"/>\n'
                 '  <xacro:arm7 prefix="" parent="post"><origin xyz="0 0 1"/></xacro:arm7>\n')
    model = RobotModel(expand_xacro(path), tip_frame='tool0')
    assert model.joint_names == [f'joint_a{i}' for i in range(1, 8)]


@pytest.mark.parametrize('name, body, arguments, words, line', [
    ('find.urdf.xacro', '  <xacro:include filename="$(find no_such_pkg)/m.xacro"/>\n', [],
     "$(find no_such_pkg): package 'no_such_pkg' is not in the ament index", 3),
    ('property.urdf.xacro', '  <link name="a"><visual><geometry>\n'
     '    <box size="${side} 1 1"/></geometry></visual></link>\n', [],
     "name 'side' is not defined when evaluating expression 'side'", 4),
    ('argument.urdf.xacro', '  <link name="$(arg missing)"/>\n', [],
     'Undefined substitution argument missing', 3),
    ('macro.urdf.xacro', '  <link name="a"/>\n  <xacro:wheel side="left"/>\n', [],
     'unknown macro name: xacro:wheel', 4),
    ('xml.urdf.xacro', '  <link name="a">\n', [], 'mismatched tag', 4),
])
def test_mistakes_are_one_sentence_with_file_and_line(tmp_path, name, body, arguments, words,
                                                      line):
    path = write(tmp_path, name, body)
    with pytest.raises(RobotModelError) as caught:
        expand_xacro(path, arguments)
    message = str(caught.value)
    assert '\n' not in message and message.startswith(f'xacro cannot expand {path}: ')
    assert words in message and f'({path}, line {line})' in message, message


def test_a_mistake_inside_a_macro_names_the_macro_and_its_file():
    with pytest.raises(RobotModelError, match=r"arm7_macro\.xacro, line 46, in macro 'arm7_"):
        expand_xacro(DUAL_ARM, ['forearm_length:=long'])


def test_arguments_are_name_colon_equals_value():
    assert parse_arguments(['a:=1', 'b:=x:=y', 'c:=']) == {'a': '1', 'b': 'x:=y', 'c': ''}
    for bad in ('a=1', ':=1', 'forearm_length'):
        with pytest.raises(RobotModelError, match='is not of the form name:=value'):
            parse_arguments([bad])
    assert is_xacro('robot.urdf.xacro') and is_xacro('robot.xacro')
    assert not is_xacro('robot.urdf')
