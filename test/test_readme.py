"""The docs stay true to the code.

The parameter tables are the nodes' declarations, and the README's Python examples run as
they are written.
"""
import os
import re
import sys

import yaml

from conftest import test_domain_id
from test_processes import NodeProcess
from trajectory_ik.core.declarations import declarations
from trajectory_ik.core.declarations import merged
from trajectory_ik.ros.arm_sim.parameters import ArmSimOptions
from trajectory_ik.ros.ik_controller.parameters import controller_declarations
from trajectory_ik.ros.parameter_docs import refresh
from trajectory_ik.ros.robot_description import RobotDescription

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(ROOT, 'README.md')
PARAMETERS = os.path.join(ROOT, 'docs', 'parameters.md')


def python_examples() -> list:
    """The README's ```python blocks, in order."""
    with open(README, encoding='utf-8') as handle:
        return re.findall(r'```python\n(.*?)```', handle.read(), re.S)


def run_example(code: str, domain: int, timeout_s: float = 120.0) -> NodeProcess:
    """Run one example as a script of its own; return the finished process."""
    script = NodeProcess([sys.executable, '-c', code], domain)
    script.wait(timeout_s)
    return script


def test_parameter_tables_match_the_declarations():
    with open(PARAMETERS, encoding='utf-8') as handle:
        text = handle.read()
    assert refresh(text) == text, (
        'docs/parameters.md is stale: run '
        '`.venv/bin/python -m trajectory_ik.ros.parameter_docs --write docs/parameters.md`')


def test_readme_starts_with_the_two_commands():
    with open(README, encoding='utf-8') as handle:
        head = handle.read().splitlines()[:8]
    assert any(line.startswith('make demo') for line in head)
    assert any(line.startswith('make test') for line in head)


def test_the_library_example_tracks_the_circle():
    library = [code for code in python_examples() if 'rclpy' not in code]
    assert len(library) == 1
    script = run_example(library[0], test_domain_id())
    assert script.process.returncode == 0, script.describe()
    rms = float(re.search(r'RMS ([0-9.]+) mm', '\n'.join(script.stdout_lines)).group(1))
    assert rms < 0.01, script.describe()


def test_the_client_example_sends_a_trajectory_and_hears_it_finish():
    client = [code for code in python_examples() if 'rclpy.init()' in code]
    assert len(client) == 1
    domain = test_domain_id()
    with NodeProcess.node('arm_sim', domain) as sim, \
            NodeProcess.node('ik_controller', domain) as controller:
        sim.wait_for_line('simulating')
        controller.wait_for_line('controlling')
        script = run_example(client[0], domain)
        assert script.process.returncode == 0, script.describe()
        words = '\n'.join(script.stdout_lines).split()
        assert words[0] == 'finished', script.describe()
        assert float(words[words.index('error') + 1]) < 0.005   # m, in real time


def test_the_parameter_examples_name_parameters_the_nodes_declare_with_values_they_take():
    with open(README, encoding='utf-8') as handle:
        blocks = re.findall(r'```yaml\n(.*?)```', handle.read(), re.S)
    declared = {
        'ik_controller': merged(controller_declarations(), declarations(RobotDescription)),
        'arm_sim': merged(declarations(ArmSimOptions), declarations(RobotDescription))}
    checked = 0
    for block in blocks:
        for node, body in yaml.safe_load(block).items():
            if node not in declared:
                continue        # a controller_manager's, say
            for name, value in body['ros__parameters'].items():
                assert name in declared[node], (node, name)
                assert declared[node][name].check(value, dof=7) is None, (node, name, value)
                checked += 1
    assert checked >= 4
