"""trajectory_ik: Cartesian hand-trajectory tracking by damped differential IK (Mitake 2013)."""
