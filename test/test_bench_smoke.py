"""``bench/run_all.py --quick`` runs every benchmark section on tiny sizes (no timings judged).

The sections run in two processes side by side, each with its own part of them (their ROS
domains differ by section): no timing is judged here, and the two cores are kept busy.
"""
import json
import math
import os
import subprocess
import sys

import pytest

from conftest import test_domain_id

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, 'bench', 'run_all.py')
#: The sections, in two halves of about the same time.
HALVES = (('view', 'pliant_real_time', 'startup', 'latency', 'ik_step', 'accuracy',
           'closed_loop'),
          ('drives', 'controller_tick', 'rate_ratio', 'corpus', 'memory', 'collision',
           'big_robot'))
SECTIONS = HALVES[0] + HALVES[1]


def numbers(value):
    """Every number in a JSON value (nested dicts and lists)."""
    if isinstance(value, bool):
        return
    if isinstance(value, (int, float)):
        yield value
    elif isinstance(value, dict):
        for item in value.values():
            yield from numbers(item)
    elif isinstance(value, list):
        for item in value:
            yield from numbers(item)


@pytest.mark.skipif(not os.path.exists(SCRIPT), reason='the bench is not in this tree')
def test_quick_bench_writes_every_section(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(test_domain_id()),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    runs = []
    for k, half in enumerate(HALVES):
        output = tmp_path / str(k)
        runs.append((output, subprocess.Popen(
            [sys.executable, SCRIPT, '--quick', '--output', str(output), '--only', *half],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)))
    results = {}
    for output, process in runs:
        stdout, stderr = process.communicate(timeout=300)
        assert process.returncode == 0, stdout[-3000:] + stderr[-3000:]
        with open(output / 'results.json') as handle:
            part = json.load(handle)
        assert part['failures'] == {}
        results.update(part)
        table = (output / 'results.md').read_text()
        assert table.startswith('| item |') and table.strip() in stdout
    for section in SECTIONS:
        assert section in results, section
        values = list(numbers(results[section]))
        assert values, section
        assert all(math.isfinite(v) for v in values), section
    assert results['ik_step']['identity']['3d']['max_relative_difference'] < 1e-10
    for plot in ('ik_step.png', 'latency.png', 'accuracy.png'):
        assert (tmp_path / '0' / plot).stat().st_size > 0
