# The impedance node for the polishing experiment (paper §5.2): joints 2, 4, 6 carry the task,
# the others are braked; the tool (wheel rim) presses on the foam with f_zd = -20 N and moves
# 100 mm along x and back in 24 s.
# The model (link_mass_error, tool_*) and the environment estimates x_e, k_e of eq. (30)
# (surface.height, surface.stiffness) are not set here: their defaults are the hardware's
# defaults with stated calibration errors (links +-5 %, tool +10 %, x_e +0.2 mm, k_e +10 %;
# ecat_arm_core/calibration.py; `ecat-arm param list impedance` on a running graph). Set them
# here or with --set to model other knowledge; link_mass_error all 0 is the exact arm.
impedance:
  ros__parameters:
    active_joints: [joint2, joint4, joint6]
    task_axes: [x, z, ry]
    stiffness: [2000.0, 2000.0, 2000.0, 100.0, 100.0, 100.0]
    damping_ratio: [0.7, 0.7, 0.7, 0.7, 0.7, 0.7]
    nullspace:
      stiffness: 10.0
      damping_ratio: 0.7
    force:
      enabled: true
      fz_desired: -20.0
      correction:
        enabled: false       # true: z_r corrected by the joint-torque force estimate
        time_constant: 0.5
        filter_time: 0.05
        tare_time: 0.2
        max_offset: 0.005
    approach_time: 2.0
    trajectory:
      enabled: true
      amplitude: 0.1
      duration: 24.0
      ramp_time: 2.0
      start_delay: 3.0
    velocity_feedforward: true
