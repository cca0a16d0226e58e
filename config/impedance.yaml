# The impedance node for the polishing experiment (paper §5.2): joints 2, 4, 6 carry the task,
# the others are braked; the tool (wheel rim) presses on the foam with f_zd = -20 N and moves
# 100 mm along x and back in 24 s. surface.height and surface.stiffness are x_e and k_e of
# eq. (30): the hardware's elastic plate (5e3 N/m) 1 mm below the wheel at its initial posture.
impedance:
  ros__parameters:
    active_joints: [joint2, joint4, joint6]
    task_axes: [x, z, ry]
    stiffness: [2000.0, 2000.0, 2000.0, 100.0, 100.0, 100.0]
    damping_ratio: [0.7, 0.7, 0.7, 0.7, 0.7, 0.7]
    nullspace:
      stiffness: 10.0
      damping_ratio: 0.7
    model_error: 1.0
    tool_offset: [0.0, 0.0, 0.135]
    tool_mass: 0.3
    tool_com: [0.0, 0.0, 0.075]
    tool_inertia: [1.575e-4, 1.575e-4, 1.35e-4]
    surface:
      height: 0.39876
      stiffness: 5000.0
    force:
      enabled: true
      fz_desired: -20.0
    approach_time: 2.0
    trajectory:
      enabled: true
      amplitude: 0.1
      duration: 24.0
      ramp_time: 2.0
      start_delay: 3.0
    velocity_feedforward: true
