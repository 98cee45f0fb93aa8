"""What a demo shows of its results: the table of hand errors and the plot of the paths.

Each result (by label) holds the reference and measured hand positions (N, 3) [m], their
``times`` since the trajectory's start [s] and ``errors`` [m], its ``duration`` [s] and
``length`` [m], and after a push (:mod:`.motions`) ``push`` [N] and the deviations
``pushed`` and ``end`` [m].
"""
from __future__ import annotations

import numpy as np


def print_table(results: dict) -> None:
    """The per-trajectory table of hand errors (and of the pushes' deviations, if any)."""
    pushed = any('push' in r for r in results.values())
    width = max([14] + [len(label) + 2 for label in results])
    print()
    print(f"{'trajectory':<{width}}{'length [m]':>11}{'time [s]':>10}{'RMS [mm]':>10}"
          f"{'max [mm]':>10}{'samples':>9}" + (f"{'push [N]':>10}{'end [mm]':>10}"
                                               if pushed else ''))
    for label, r in results.items():
        e = r['errors']
        row = (f'{label:<{width}}{r["length"]:>11.3f}{r["duration"]:>10.2f}'
               f'{1e3 * np.sqrt(np.mean(e ** 2)):>10.4f}{1e3 * np.max(e):>10.4f}{len(e):>9d}')
        if 'push' in r:
            row += f'{r["push"]:>10.1f}{1e3 * r["end"]:>10.4f}'
        print(row)
    print()


#: The title of each demo's plot.
PLOT_TITLES = {
    'demo': 'trajectory_ik: 7-DOF arm, ik_controller + arm_sim over ROS 2 topics',
    'pliant': 'trajectory_ik: arm_sim in pliant mode (soft joints) vs stiff servos, pushed',
    'dual_arm': 'trajectory_ik: two arms of one robot, two ik_controllers, one arm_sim',
}


def write_plot(results: dict, path: str, title: str = PLOT_TITLES['demo']) -> None:
    """Reference vs actual path (y–z plane) per trajectory, and hand error over time."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(2, len(results), figsize=(5.5 * len(results), 8.5))
    axes = np.atleast_2d(axes).reshape(2, -1)
    for column, (label, r) in enumerate(results.items()):
        top, bottom = axes[0, column], axes[1, column]
        top.plot(r['reference'][:, 1], r['reference'][:, 2], '--', lw=2.5, color='0.6',
                 label='reference traj(t)')
        top.plot(r['actual'][:, 1], r['actual'][:, 2], '-', lw=1.0, color='tab:orange',
                 label='hand (measured)')
        top.set_title(f'{label}: hand path')
        top.set_xlabel('y [m]')
        top.set_ylabel('z [m]')
        top.set_aspect('equal', adjustable='datalim')
        top.legend(loc='upper right', fontsize=8)
        bottom.plot(r['times'], 1e3 * r['errors'], color='tab:blue', lw=0.8)
        bottom.set_title(f"{label}: hand error, RMS {1e3 * np.sqrt(np.mean(r['errors'] ** 2)):.3f}"
                         ' mm')
        bottom.set_xlabel('time [s]')
        bottom.set_ylabel('|reference − hand| [mm]')
        bottom.grid(alpha=0.3)
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)
