"""The note's §7.2 reproduced: test-simulation iterations vs. pliant tracking error; and speed.

    .venv/bin/python bench/pliant_lcp_study.py [--output bench_output] [--docs]

Part 1 (§7.2). The note's two-link arm (``planar2``: two 0.5 m links of 1 kg) is held still
against gravity with both links horizontal (where gravity loads the joints most), then follows
a slow joint trajectory, with soft joints (K = 50 N·m/rad, D = 20 N·m·s/rad, Springhead's
sample values). The offset comes from a test simulation whose joints are driven rigidly (the
note's "joint dampers at their maximum": velocity motors at the effort limit) with
n_iter ∈ {1, 5, 15, 50, 100} solver iterations; the real step uses Springhead's default 15.
Rows: the test simulation started cold each step (the note's setting: the world is rolled
back, so the solver starts from nothing), the same warm-started with the previous step's
offset, and the references: the soft PD alone (no offset), stiff PD (K = 5000, D = 500, no
offset), stiff velocity servos (15 and 50 iterations), the RNEA offset, and Springhead's
sample taken literally (test drive to ω_{n+1}).

Part 2 (speed and agreement, the 7-DOF arm). Wall time per pliant step, lock-step in process,
with the robot-only test client and with ``saveState``/``restoreState`` in the world (the two
give the same offsets: checked here too), with the RNEA offset, and plain velocity stepping;
then the controller and the pliant arm together on a hand circle. And how close the
test-simulation offsets are to RNEA along that circle.

Writes ``<output>/pliant_lcp_study.json`` and ``.png`` and prints markdown tables; ``--docs``
also copies the plot to ``docs/pliant_lcp_study.png``.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import sys
import time
from typing import Optional

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from trajectory_ik.core import bundled_robots as bundled  # noqa: E402
from trajectory_ik.core import RobotModel  # noqa: E402
from trajectory_ik.core import TrackingController  # noqa: E402
from trajectory_ik.demo import example_paths as paths  # noqa: E402
from trajectory_ik.sim import ArmSimulation  # noqa: E402

from pliant_variants import save_restore_offset  # noqa: E402  (bench/, beside this file)
from pliant_variants import StudyDrive  # noqa: E402

ITERATIONS = (1, 5, 15, 50, 100)
SOFT = (50.0, 20.0)
STIFF = (5000.0, 500.0)
REAL_ITERATIONS = 15          # Springhead's default, for the real step
DT = 0.001
HOLD_POSE = (0.0, 0.0)        # both links horizontal
HOLD_S = 4.0
SETTLED_S = 1.0               # the steady state: the last second of holding
MOVE_S = 3.0                  # the slow trajectory: 3 s out, 3 s back
SWING = np.array([-0.8, 1.2])
FEEDBACK_GAIN = 10.0          # the velocity servos' K_q (the controller's default)


@contextlib.contextmanager
def quiet():
    """Silence PyBullet's C-level chatter on stdout (URDF warnings) while loading."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, 'w') as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)


def new_sim(model, **kwargs) -> ArmSimulation:
    with quiet():
        return ArmSimulation(model, time_step=DT, **kwargs)


def slow_trajectory(t: float) -> np.ndarray:
    """θ(t) of the slow move: out along SWING in MOVE_S seconds and back (cosine)."""
    period = 2.0 * MOVE_S
    phase = 2.0 * math.pi * min(t, period) / period
    return np.array(HOLD_POSE) + SWING * (1.0 - math.cos(phase)) / 2.0


def targets(kind: str, n: int):
    """Target (θ_{n+1}, ω_{n+1}) at step n, with ω_{n+1} = (θ_{n+1} − θ_n)/Δt as in §3.2."""
    if kind == 'hold':
        return np.array(HOLD_POSE), np.zeros(2)
    theta_next = slow_trajectory((n + 1) * DT)
    return theta_next, (theta_next - slow_trajectory(n * DT)) / DT


def run(model, kind: str, stepper, sim) -> dict:
    """Run a hold or a trajectory with ``stepper(theta, omega)``; joint errors [rad]."""
    steps = int(round((HOLD_S if kind == 'hold' else 2.0 * MOVE_S + 0.5) / DT))
    errors = np.empty(steps)
    for n in range(steps):
        theta, omega = targets(kind, n)
        stepper(theta, omega)
        errors[n] = np.abs(theta - sim.joint_positions()).max()
    if not np.all(np.isfinite(errors)):
        return {'steady': math.inf, 'rms': math.inf, 'max': math.inf}
    return {'steady': float(errors[-int(SETTLED_S / DT):].mean()),
            'rms': float(np.sqrt(np.mean(errors ** 2))), 'max': float(errors.max())}


def pliant_row(model, label: str, *, gains=SOFT, **options) -> dict:
    """A pliant configuration, held still and on the slow trajectory."""
    row = {'label': label}
    for kind in ('hold', 'trajectory'):
        sim = new_sim(model, solver_iterations=REAL_ITERATIONS, initial_positions=HOLD_POSE)
        drive = StudyDrive(sim, stiffness=gains[0], damping=gains[1], **options)
        tested = drive.offset_source == 'test_simulation'
        offset_errors = []

        def stepper(theta, omega):
            if tested:
                q, v, _ = sim.joint_state()
                # RNEA's offset for the same state and drive: what the test should find.
                exact = drive.inverse_dynamics_offset(drive.drive_velocity(omega, v, None),
                                                      q, v)
            applied = drive.step(theta, omega)
            if tested:
                offset_errors.append(float(np.abs(applied.offset - exact).max()))
        with quiet():
            row[kind] = run(model, kind, stepper, sim)
        if tested:
            # Held still: once settled (the last second); moving: RMS over the run.
            errors = np.array(offset_errors)
            row[kind]['offset_error'] = float(
                errors[-int(SETTLED_S / DT):].mean() if kind == 'hold'
                else np.sqrt(np.mean(errors ** 2)))
        sim.close()
    return row


def servo_row(model, label: str, iterations: int) -> dict:
    row = {'label': label}
    for kind in ('hold', 'trajectory'):
        sim = new_sim(model, solver_iterations=iterations, initial_positions=HOLD_POSE)

        def stepper(theta, omega):
            # The controller's command: ω_{n+1} + K_q (θ_n − q_n).
            sim.step(omega + FEEDBACK_GAIN * (theta - DT * omega - sim.joint_positions()))
        row[kind] = run(model, kind, stepper, sim)
        sim.close()
    return row


def study() -> dict:
    model = RobotModel.from_file(bundled.urdf_path('planar2'))
    rows = [pliant_row(model, 'soft PD alone (no offset)', offset=False),
            pliant_row(model, 'stiff PD, K = 5000, D = 500 (no offset)', offset=False,
                       gains=STIFF),
            servo_row(model, 'stiff velocity servos, 15 iterations', 15),
            servo_row(model, 'stiff velocity servos, 50 iterations', 50)]
    for warm in (False, True):
        for n in ITERATIONS:
            rows.append(pliant_row(model, f"pliant, {'warm' if warm else 'cold'} test, "
                                   f'n_iter = {n}', test_iterations=n, warm_start=warm))
            rows[-1].update(iterations=n, warm=warm)
    rows.append(pliant_row(model, 'pliant, RNEA offset', offset_source='inverse_dynamics'))
    for n in (15, 50):
        rows.append(pliant_row(model, f'pliant, literal Springhead drive (v* = ω), cold, '
                               f'n_iter = {n}', test_iterations=n, warm_start=False,
                               literal_drive=True))
    return {'arm': 'planar2', 'soft_gains': SOFT, 'real_step_iterations': REAL_ITERATIONS,
            'hold_pose': HOLD_POSE, 'rows': rows}


# -- part 2: speed on arm7 -----------------------------------------------------------------------


def speed(rounds: int = 7, steps: int = 400) -> dict:
    """Wall time per step on arm7, median over interleaved rounds (the machine is shared)."""
    model = RobotModel.from_file(bundled.urdf_path('arm7'))
    q0 = bundled.ready_pose('arm7', 7)
    amplitude = np.array([0.3, 0.2, 0.3, 0.2, 0.3, 0.3, 0.3])
    start = model.forward_kinematics(q0).translation
    times, positions, velocities = paths.circle(start, radius=0.1, speed=0.2, turns=3)

    def target(n):
        t = (n + 1) * DT
        theta = q0 + amplitude * np.sin(np.array([t, t - DT]))[:, None]
        return theta[0], (theta[0] - theta[1]) / DT

    def joint_space(sim, options):
        drive = None if options is None else StudyDrive(sim, **options)
        with quiet():
            if drive is not None:
                drive.prepare()
        counter = [0]

        def run(count):
            for _ in range(count):
                n = counter[0]
                counter[0] += 1
                theta, omega = target(n)
                if drive is None:
                    sim.step(omega + FEEDBACK_GAIN * (theta - DT * omega
                                                      - sim.joint_positions()))
                else:
                    drive.step(theta, omega)
        return run

    def with_controller(sim, pliant):
        controller = TrackingController(model, DT)
        drive = StudyDrive(sim) if pliant else None
        with quiet():
            if drive is not None:
                drive.prepare()
        counter = [0]

        def run(count):
            for _ in range(count):
                if counter[0] == 1:
                    controller.set_trajectory(sim.time, times, positions,
                                              linear_velocities=velocities)
                counter[0] += 1
                tick = controller.tick(sim.time, sim.joint_positions())
                if drive is None:
                    sim.step(tick.command)
                else:
                    drive.step(tick.theta, tick.omega)
        return run

    methods = [
        ('velocity stepping (stiff servos)', lambda sim: joint_space(sim, None), 1),
        ('pliant, test client, 100 it., warm (default)',
         lambda sim: joint_space(sim, dict(test_iterations=100)), 1),
        ('pliant, test client, 100 it., cold',
         lambda sim: joint_space(sim, dict(test_iterations=100, warm_start=False)), 1),
        ('pliant, test client, 15 it., warm',
         lambda sim: joint_space(sim, dict(test_iterations=15)), 1),
        ('pliant, RNEA offset',
         lambda sim: joint_space(sim, dict(offset_source='inverse_dynamics')), 1),
        ('pliant, saveState/restoreState, 100 it., warm',
         lambda sim: joint_space(sim, dict(test_iterations=100, save_restore=True)),
         8),
        ('controller + velocity arm (lock-step, circle)',
         lambda sim: with_controller(sim, False), 1),
        ('controller + pliant arm (lock-step, circle)',
         lambda sim: with_controller(sim, True), 1)]
    sims, runners = [], []
    for _, make, _ in methods:
        sims.append(new_sim(model))
        runners.append(make(sims[-1]))
    samples = [[] for _ in methods]
    for _ in range(rounds):
        for index, (_, _, slower) in enumerate(methods):
            count = max(10, steps // slower)
            started = time.perf_counter()
            runners[index](count)
            samples[index].append((time.perf_counter() - started) / count)
    for sim in sims:
        sim.close()
    results = {}
    base = np.array(samples[0])
    for (label, _, _), sample in zip(methods, samples):
        seconds = float(np.median(sample))
        results[label] = {'us_per_step': seconds * 1e6, 'real_time_factor': DT / seconds,
                          'vs_velocity_stepping': float(np.median(np.array(sample) / base))}
    return results


def offsets_against_rnea(max_steps: Optional[int] = None) -> dict:
    """Along a circle: max |τ_test − τ_RNEA| for each way of running the test simulation."""
    model = RobotModel.from_file(bundled.urdf_path('arm7'))
    q0 = bundled.ready_pose('arm7', 7)
    start = model.forward_kinematics(q0).translation
    times, positions, velocities = paths.circle(start, radius=0.1, speed=0.2)
    results = {}
    for label, options in [('test simulation, cold, 100 it.', dict(warm_start=False)),
                           ('test simulation, warm, 100 it.', dict()),
                           ('test simulation, warm, 15 it.', dict(test_iterations=15))]:
        sim = new_sim(model)
        drive = StudyDrive(sim, **options)
        controller = TrackingController(model, DT)
        differences, same, largest = [], [], 0.0
        steps = int(round((times[-1] + 0.3) / DT))
        steps = steps if max_steps is None else min(steps, max_steps)
        for k in range(steps):
            t = sim.time
            if k == 1:
                controller.set_trajectory(t, times, positions, linear_velocities=velocities)
            tick = controller.tick(t, sim.joint_positions())
            q, v, _ = sim.joint_state()
            v_star = drive.drive_velocity(tick.omega, v, None)
            exact = drive.inverse_dynamics_offset(v_star, q, v)
            largest = max(largest, float(np.abs(exact).max()))
            if k % 100 == 0:
                # The same test step both ways (before the real step changes anything).
                with quiet():
                    fast = drive.test_offset(v_star)
                slow = save_restore_offset(drive, v_star)
                same.append(float(np.abs(fast - slow).max()))
            applied = drive.step(tick.theta, tick.omega)
            differences.append(float(np.abs(applied.offset - exact).max()))
        results[label] = {'max_vs_rnea_nm': max(differences),
                          'median_vs_rnea_nm': float(np.median(differences)),
                          'test_client_vs_save_restore_nm': max(same),
                          'largest_offset_nm': largest}
        sim.close()
    return results


# -- output ---------------------------------------------------------------------------------------


def mrad(value: float) -> str:
    if value is None:
        return '–'
    if not math.isfinite(value):
        return 'diverged'
    value *= 1e3
    return f'{value:.3g}' if value >= 1e-3 else f'{value:.1e}'


def newton_metres(value) -> str:
    return '–' if value is None else f'{value:.1e}'


def markdown(result: dict) -> str:
    lines = ['| planar2, soft joints K = 50, D = 20 unless noted | held still: steady-state '
             'error [mrad] | offset error [N·m] | slow trajectory: RMS error [mrad] | '
             'max [mrad] | RMS offset error [N·m] |', '|---|---:|---:|---:|---:|---:|']
    for row in result['study']['rows']:
        hold, move = row['hold'], row['trajectory']
        lines.append(f"| {row['label']} | {mrad(hold['steady'])} | "
                     f"{newton_metres(hold.get('offset_error'))} | {mrad(move['rms'])} | "
                     f"{mrad(move['max'])} | {newton_metres(move.get('offset_error'))} |")
    lines += ['', '| arm7, lock-step in process, one core | µs per step | real-time factor '
              'at 1 kHz | time vs. velocity stepping |', '|---|---:|---:|---:|']
    for label, row in result['speed'].items():
        lines.append(f"| {label} | {row['us_per_step']:.0f} | "
                     f"{row['real_time_factor']:.1f}× | {row['vs_velocity_stepping']:.1f}× |")
    lines += ['', '| arm7, offsets along a hand circle | max \\|τ_test − τ_RNEA\\| [N·m] | '
              'median [N·m] | max \\|test client − saveState/restoreState\\| [N·m] |',
              '|---|---:|---:|---:|']
    for label, row in result['agreement'].items():
        lines.append(f"| {label} | {row['max_vs_rnea_nm']:.1e} | "
                     f"{row['median_vs_rnea_nm']:.1e} | "
                     f"{row['test_client_vs_save_restore_nm']:.1e} |")
    return '\n'.join(lines)


def plot(result: dict, path: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    rows = result['study']['rows']
    figure, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    references = [(rows[0], 'soft PD alone', 'tab:red'),
                  (rows[1], 'stiff PD 5000/500', 'tab:purple'),
                  (rows[3], 'stiff velocity servos (50 it.)', 'tab:gray')]
    for axis, (kind, key, title) in zip(axes, [('hold', 'steady', 'held still against '
                                                'gravity: steady-state error'),
                                               ('trajectory', 'rms', 'slow trajectory: '
                                                'RMS error')]):
        for warm, style in ((False, 'o-'), (True, 's--')):
            series = [r for r in rows if r.get('warm') is warm and 'iterations' in r]
            axis.loglog([r['iterations'] for r in series],
                        [max(r[kind][key], 1e-12) * 1e3 for r in series], style,
                        label='pliant, ' + ('warm-started' if warm else 'cold (the note)')
                        + ' test simulation')
        for row, label, colour in references:
            axis.axhline(max(row[kind][key], 1e-12) * 1e3, color=colour, linestyle=':',
                         label=label)
        axis.axvline(15, color='k', alpha=0.15)
        axis.axvline(50, color='k', alpha=0.15)
        axis.set_xlabel('test-simulation solver iterations n_iter')
        axis.set_title(title, fontsize=10)
        axis.grid(True, which='both', alpha=0.3)
    axes[0].set_ylabel('joint error [mrad]')
    axes[1].legend(fontsize=7, loc='lower left')
    figure.suptitle('§7.2: two-link arm (1 kg per link), soft joints K = 50 N·m/rad, '
                    'D = 20 N·m·s/rad', fontsize=10)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def main(argv=None) -> int:
    global HOLD_S, SETTLED_S, MOVE_S
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--output', default=os.path.join(ROOT, 'bench_output'))
    parser.add_argument('--docs', action='store_true',
                        help='also copy the plot to docs/pliant_lcp_study.png')
    parser.add_argument('--quick', action='store_true',
                        help='tiny durations (a smoke test; the numbers mean nothing)')
    args = parser.parse_args(argv)
    os.makedirs(args.output, exist_ok=True)
    if args.quick:
        HOLD_S, SETTLED_S, MOVE_S = 0.2, 0.05, 0.1
        result = {'study': study(), 'speed': speed(rounds=1, steps=10),
                  'agreement': offsets_against_rnea(max_steps=120)}
    else:
        result = {'study': study(), 'speed': speed(), 'agreement': offsets_against_rnea()}
    with open(os.path.join(args.output, 'pliant_lcp_study.json'), 'w') as handle:
        json.dump(result, handle, indent=1)
    png = os.path.join(args.output, 'pliant_lcp_study.png')
    plot(result, png)
    if args.docs and not args.quick:
        shutil.copyfile(png, os.path.join(ROOT, 'docs', 'pliant_lcp_study.png'))
    print(markdown(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
