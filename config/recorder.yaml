# The recorder (ecat_arm/nodes/recorder.py): what goes into bags/<run>/ (rosbag2 MCAP).
# bag_dir, experiment, run_parameters and git_revision are filled in by `ecat-arm run`.
recorder:
  ros__parameters:
    # every topic of the graph; "name" (type known or discovered) or "name:pkg/msg/Type"
    topics:
      - /clock
      - /joint_states
      - /motor_states
      - /joint1/motor_torque_command
      - /joint2/motor_torque_command
      - /joint3/motor_torque_command
      - /joint4/motor_torque_command
      - /joint5/motor_torque_command
      - /joint6/motor_torque_command
      - /joint7/motor_torque_command
      - /desired_joint_torques
      - /ft_sensor/wrench
      - /impedance/pose
      - /impedance/reference_pose
      - /hardware/true_friction
      - /diagnostics
      - /parameter_events
      - /rosout
    # a killed recorder loses at most this many seconds (wall clock) of messages
    flush_period: 1.0
    # reliable keep-last history per subscription: deep enough for 1 kHz bursts
    queue_depth: 1000
    # /recorder/progress every this much simulated time (the lock-step hardware waits on it)
    progress_period: 0.05
