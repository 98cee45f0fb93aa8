"""Section 7 of ``make bench``: the 1 kHz loop alone, beside ``arm_view``, beside the recorder.

The loop is section 2's "node as a process" run (``arm_sim`` paced to the wall clock at 1 kHz,
``ik_controller`` on its 1 kHz timer, tracking a circle; figures from the controller's own
diagnostics and from a receiver of its commands). It runs in interleaved rounds under three
conditions: nothing else (the baseline), ``arm_view`` serving a connected viewer
(``test/viewer_client.py``: the page's websocket without the drawing, which a browser does on
its own machine's GPU; here it would render in software and measure that instead), and
the recorder writing every topic of the loop to a temporary MCAP file. Each condition's
figures are the medians over its rounds, each ratio against the baseline of the same round.
"""
from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import time
import urllib.request

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                'test'))
from viewer_client import free_port  # noqa: E402  (test/, on the path above)
from viewer_client import ViewerClient  # noqa: E402

CONDITIONS = ('alone', 'arm_view', 'recorder')
START_TIMEOUT_S = 60.0


def wait_for_page(port: int) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        try:
            with urllib.request.urlopen(f'http://127.0.0.1:{port}', timeout=5):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise RuntimeError(f'arm_view did not serve its page on port {port}') from None
            time.sleep(0.2)


def wait_for_line(path: str, text: str) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        with open(path) as handle:
            if text in handle.read():
                return
        if time.monotonic() > deadline:
            raise RuntimeError(f"no '{text}' in {path}")
        time.sleep(0.2)


def cpu_seconds(pid: int) -> float:
    """The CPU time a process has used so far, all its threads [s] (Linux /proc)."""
    with open(f'/proc/{pid}/stat') as handle:
        fields = handle.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


@contextlib.contextmanager
def beside(condition: str, bench, domain: int, log_dir: str, name: str):
    """The helper process of a condition, running and (for arm_view) watched; yields stats."""
    stats = {}
    if condition == 'alone':
        yield stats
        return
    if condition == 'arm_view':
        port = free_port()
        command = bench.node_command('arm_view', f'port:={port}')
    else:
        folder = tempfile.mkdtemp(prefix='recording_', dir=log_dir)
        command = bench.node_command('recorder', f'path:={os.path.join(folder, "run.mcap")}')
    process = bench.start_process(command, domain, log_dir, name)
    client = None
    try:
        if condition == 'arm_view':
            wait_for_page(port)
            client = ViewerClient(port)
        else:
            wait_for_line(os.path.join(log_dir, name + '.log'), 'recording')
        started = (time.monotonic(), client.messages if client else 0, cpu_seconds(process.pid))
        yield stats
        elapsed = time.monotonic() - started[0]
        stats['cpu_share'] = (cpu_seconds(process.pid) - started[2]) / elapsed
        if client is not None:
            stats['view_messages_per_s'] = (client.messages - started[1]) / elapsed
    finally:
        if client is not None:
            client.close()
        stats['exit_code'] = bench.stop_processes([process])[0]


def condition_summary(rounds: list) -> dict:
    """Medians over a condition's rounds of the loop's figures."""
    keys = ('node_timer_rate_hz', 'node_missed_fraction', 'receiver_rate_hz')
    out = {key: float(np.median([r[key] for r in rounds if key in r] or [np.nan]))
           for key in keys}
    out['receiver_interval_p99_ms'] = float(np.median(
        [r['receiver_interval_ms']['p99'] for r in rounds]))
    out['node_tick_mean_ms'] = float(np.median(
        [r['node_tick_mean_ms']['median'] for r in rounds if 'node_tick_mean_ms' in r]
        or [np.nan]))
    out['rounds'] = len(rounds)
    return out


def bench_view(model, quick: bool, log_dir: str, bench) -> dict:
    """Run the three conditions in interleaved rounds; ``bench`` is ``run_all``'s module."""
    duration = 0.5 if quick else 10.0
    rounds = 1 if quick else 5   # the median of five shrugs off one round a stray load hit
    domain = bench.domain_id(70)
    runs = {condition: [] for condition in CONDITIONS}
    helpers = {condition: [] for condition in CONDITIONS}
    sim = bench.start_process(bench.node_command('arm_sim'), domain, log_dir, 'arm_sim_view')
    try:
        for k in range(rounds):
            order = CONDITIONS[k % 3:] + CONDITIONS[:k % 3]
            for condition in order:
                name = f'{condition}_{k}'
                with beside(condition, bench, domain, log_dir, name) as stats:
                    runs[condition].append(bench.node_processes(model, domain, duration,
                                                                log_dir))
                helpers[condition].append(stats)
    finally:
        sim_code = bench.stop_processes([sim])[0]
    result = {'duration_s': duration, 'arm_sim_exit_code': sim_code,
              'runs': runs, 'helpers': helpers,
              'conditions': {c: condition_summary(runs[c]) for c in CONDITIONS}}
    alone = runs['alone']
    for condition in CONDITIONS[1:]:
        result['conditions'][condition]['receiver_p99_over_alone'] = float(np.median(
            [b['receiver_interval_ms']['p99'] / a['receiver_interval_ms']['p99']
             for a, b in zip(alone, runs[condition])]))
    rates = [s['view_messages_per_s'] for s in helpers['arm_view']
             if 'view_messages_per_s' in s]
    result['view_messages_per_s'] = float(np.median(rates)) if rates else float('nan')
    for condition in CONDITIONS[1:]:   # what the process beside the loop used of one core
        result['conditions'][condition]['cpu_share'] = float(np.median(
            [s['cpu_share'] for s in helpers[condition] if 'cpu_share' in s] or [np.nan]))
    return result


def table_rows(view: dict, add, fmt) -> None:
    """Add section 7's rows to ``run_all``'s table."""
    alone = view['conditions']['alone']
    for condition in CONDITIONS[1:]:
        c = view['conditions'][condition]
        label = ('arm_view beside, a client connected' if condition == 'arm_view'
                 else 'recorder beside, every topic')
        add(f'7. 1 kHz loop, {label}', 'node Hz; missed %; command interval p99 ms',
            f"{fmt(c['node_timer_rate_hz'], 5)}; {fmt(100 * c['node_missed_fraction'])}; "
            f"{fmt(c['receiver_interval_p99_ms'])}; it used {fmt(100 * c['cpu_share'])} % "
            'of a core',
            f"alone {fmt(alone['node_timer_rate_hz'], 5)}; "
            f"{fmt(100 * alone['node_missed_fraction'])}; "
            f"{fmt(alone['receiver_interval_p99_ms'])} (p99 ratio "
            f"{fmt(c['receiver_p99_over_alone'])}×)", 'unchanged')
