# The whole graph in free space: seven PD-ADRC servos holding the arm against gravity through the
# impedance node (all joints active, 6-D task, no trajectory). Used by `ecat-arm perf`.
experiment:
  name: free_space
  kind: free
  description: all seven joints under impedance control in free space
  duration: 5.0
  seed: 1
  controller: pd_adrc
  nodes: [hardware, joint1_torque_servo, joint2_torque_servo, joint3_torque_servo,
          joint4_torque_servo, joint5_torque_servo, joint6_torque_servo, joint7_torque_servo,
          impedance, recorder]
parameters:
  impedance:
    ros__parameters:
      active_joints: [joint1, joint2, joint3, joint4, joint5, joint6, joint7]
      task_axes: [x, y, z, rx, ry, rz]
      force: {enabled: false}
      trajectory: {enabled: false}
