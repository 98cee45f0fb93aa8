"""``bench/run_all.py --quick`` runs every benchmark section on tiny sizes (no timings judged)."""
import json
import math
import os
import subprocess
import sys

import pytest

from conftest import test_domain_id

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, 'bench', 'run_all.py')
SECTIONS = ('ik_step', 'controller_tick', 'latency', 'closed_loop', 'accuracy', 'startup',
            'view', 'collision', 'memory', 'big_robot', 'pliant_real_time', 'rate_ratio',
            'corpus', 'drives')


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
    run = subprocess.run([sys.executable, SCRIPT, '--quick', '--output', str(tmp_path)],
                         env=env, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    with open(tmp_path / 'results.json') as handle:
        results = json.load(handle)
    assert results['failures'] == {}
    for section in SECTIONS:
        assert section in results, section
        values = list(numbers(results[section]))
        assert values, section
        assert all(math.isfinite(v) for v in values), section
    assert results['ik_step']['identity']['3d']['max_relative_difference'] < 1e-10
    for plot in ('ik_step.png', 'latency.png', 'accuracy.png'):
        assert (tmp_path / plot).stat().st_size > 0
    table = (tmp_path / 'results.md').read_text()
    assert table.startswith('| item |') and table.strip() in run.stdout
