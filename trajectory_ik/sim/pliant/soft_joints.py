"""Soft joints of pliant tracking (the note's §7): an implicit spring-damper, stable always.

Over a physics step, with e = θ − q and s = ω − v and an offset torque that already carries the
arm along the virtual trajectory, the spring-damper torque τ_pd and the external joint torques
τ_ext leave M(s_{n+1} − s_n) = −Δt (τ_pd + τ_ext), and the integrator e_{n+1} = e_n + Δt·s_{n+1}.
An explicit PD, τ_pd = K e_n + D s_n, is forward Euler: it diverges as soon as Δt·D exceeds about
twice a joint's inertia (arm7's wrist with D = 20 N·m·s/rad: a test shows it). Here τ_pd is the
spring-damper at the *end* of the step, as an LCP with a soft joint constraint has it::

    τ_pd = K e_{n+1} + D s_{n+1} = M A⁻¹ (K e_n + G s_n + τ_ext) − τ_ext,
    A = M + Δt G,  G = D + Δt K,

with M = M(q_n) the joint-space inertia. That is backward Euler for ``M ë + D ė + K e = −τ_ext``,
and its energy E = ½ sᵀ M s + ½ eᵀ K e obeys, for any symmetric M > 0, diagonal K, D ≥ 0 and
any Δt,

    E_{n+1} − E_n = −Δt s_{n+1}ᵀ D s_{n+1} − ½ ΔsᵀMΔs − ½ ΔeᵀKΔe − Δt s_{n+1}ᵀ τ_ext,

so without external forces E never grows, whatever the gains in [0, ∞) (tests check it on
arm7 over K ∈ [0, 1e5] N·m/rad, D ∈ [0, 1e4] N·m·s/rad), and with them the arm is passive;
at rest under a push, K e = −τ_ext exactly (the static compliance is K⁻¹, a test checks
J K⁻¹ Jᵀ F). What the proof leaves out: M(q) changes along the motion (a second-order term
½ sᵀ(M_{n+1} − M_n)s), the offset is only as exact as its source, the torque clip, and
contacts: PyBullet solves them in the real step after τ_pd is fixed, so against an obstacle
τ_pd acts explicitly (stable, but a light joint is less stiff against a contact by the factor
M/(M + Δt G)).

Units: radians, seconds, newton-metres. Vectors are in command order.
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from trajectory_ik.sim.drive_model import per_joint
from trajectory_ik.sim.drive_model import Value

#: ``solve(diagonal, y)``: (M + diag(diagonal))⁻¹ y, with M = M(q_n) the joint-space inertia.
InertiaSolve = Callable[[np.ndarray, np.ndarray], np.ndarray]


class SoftJoints:
    """A spring K and a damper D per joint, evaluated implicitly (see the module docstring).

    Args:
        dof: number of joints.
        time_step: Δt [s].

    Attributes:
        stiffness: K [N·m/rad] per joint.
        damping: D [N·m·s/rad] per joint.
    """

    def __init__(self, dof: int, time_step: float):
        self.dof = dof
        self._dt = time_step
        self.stiffness = np.zeros(dof)
        self.damping = np.zeros(dof)
        self._g = np.zeros(dof)

    def set_gains(self, stiffness: Optional[Value] = None,
                  damping: Optional[Value] = None) -> None:
        """Change K, D or both (None keeps one).

        Raises:
            SimulationError: on an invalid gain (then neither changes).
        """
        new_k = (self.stiffness if stiffness is None
                 else per_joint(stiffness, self.dof, 'stiffness'))
        new_d = self.damping if damping is None else per_joint(damping, self.dof, 'damping')
        self.stiffness, self.damping = new_k, new_d
        self._g = new_d + self._dt * new_k                    # G = D + Δt·K

    @property
    def active(self) -> bool:
        """Whether any joint has a spring or a damper."""
        return bool(self._g.any())

    def torque(self, solve: InertiaSolve, error: np.ndarray, velocity_error: np.ndarray,
               external: Optional[np.ndarray] = None) -> np.ndarray:
        """The implicit spring-damper torque K e_{n+1} + D s_{n+1} for the step it causes.

        Args:
            solve: (M + diag(d))⁻¹ y at q_n (see :data:`InertiaSolve`).
            error: θ_{n+1} − q_n − Δt v* [rad] (= θ_n − q_n when v* follows the trajectory).
            velocity_error: ω_{n+1} − v* [rad/s].
            external: τ_ext [N·m] known before the step, or None for none.

        Returns:
            τ_pd = M A⁻¹ (K e + G s + τ_ext) − τ_ext [N·m].
        """
        g = self._g
        predicted = self.stiffness * error + self.damping * velocity_error
        if not g.any():
            return predicted
        total = predicted if external is None else predicted + external
        x = solve(self._dt * g, total)
        # M A⁻¹ y = y − Δt G A⁻¹ y; minus τ_ext, that is:
        return predicted - self._dt * g * x
