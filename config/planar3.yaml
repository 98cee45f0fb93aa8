# The 3-link planar arm: one redundant degree of freedom, so the rest-pose pullback shows.
# Use:  ros2 run trajectory_ik arm_sim --ros-args --params-file config/planar3.yaml
#       ros2 run trajectory_ik ik_controller --ros-args --params-file config/planar3.yaml
# (from the venv: .venv/bin/arm_sim and .venv/bin/ik_controller take the same arguments)
ik_controller:
  ros__parameters:
    urdf_path: package://trajectory_ik/urdf/planar3.urdf
    control_rate: 1000.0
    epsilon: 0.02
    damping: constant
    pullback_gain: 2.0
    model_correction: true
    joint_feedback_gain: 10.0
    track_orientation: false
    max_linear_speed: 0.25
    joint_state_timeout: 0.1
arm_sim:
  ros__parameters:
    urdf_path: package://trajectory_ik/urdf/planar3.urdf
    time_step: 0.001
    real_time_factor: 1.0
    solver_iterations: 50
    gravity: [0.0, 0.0, -9.81]
    command_timeout: 0.1
    control_mode: velocity
