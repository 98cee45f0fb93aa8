"""The compiled hot paths: one source each, ahead-of-time compiled, JIT or plain Python.

``jit`` chooses the form (and says which); ``chain`` is the chain's forward kinematics and tip
Jacobian, ``ik_step`` the IK step, ``tick`` the per-joint arithmetic of a controller tick,
``trajectory_sample`` one sample of a hand trajectory; ``pair_bounds`` the collision pairs'
broad phase, distance bounds, rows and checks of a tick, ``safe_step`` its constrained step,
``least_distance`` the QP under it; ``aot_build`` builds the ahead-of-time module. Nothing is
imported here: the build chooses its form before the kernels load.
"""

__all__ = ['aot_build', 'chain', 'ik_step', 'jit', 'least_distance', 'pair_bounds',
           'safe_step', 'tick', 'trajectory_sample']
