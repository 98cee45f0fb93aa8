"""ROS 2: the executables, each in a package of its own, and the layer they share.

:mod:`.ik_controller`, :mod:`.arm_sim`, :mod:`.arm_view` and :mod:`.recorder` are the
executables (each imported by its own process, so the controller's never loads the simulator,
the viewer or rosbags). What several of them use is here: :mod:`.cdr` (the 1 kHz messages as
bytes), :mod:`.names` (topics and QoS), :mod:`.parameter_table` (declarations as ROS
parameters), :mod:`.process` (the shared ``main``), :mod:`.robot_description` (the robot
parameters and the model from them), :mod:`.obstacle_messages` (obstacles from markers and
parameter files), :mod:`.joint_state_decoding`, :mod:`.conversions`, :mod:`.throttled_log`,
:mod:`.listeners` (who subscribes), :mod:`.polled_subscriptions` and :mod:`.parameter_docs`
(docs/parameters.md).
"""
