# The hardware node: EtherCAT bus, CiA 402 drives, flexible-joint actuators, PyBullet arm and world.
# Every parameter and its range: `ecat-arm param list hardware` on a running graph, or
# ecat_arm_core/hardware.py (HARDWARE_PARAMETERS). Per-joint plant parameters (joint1..joint7):
# rotor_inertia, motor_damping, stiffness, coulomb_friction, static_friction, stribeck_velocity,
# viscous_friction, joint_damping, torque_limit (rated torque 0x6076, Nm), max_torque (0x6072,
# per mille of torque_limit, default 2000), sensor_noise, sensor_bias, urdf_joint; their
# defaults are docs/design.md §3's table (joint 4: F_s = 22 Nm, the paper's figure).
hardware:
  ros__parameters:
    urdf: ''                 # empty: KUKA LBR iiwa of pybullet_data
    cycle_time: 0.001        # bus cycle h (s), 0.00025 .. 0.004
    io_delay_cycles: 1       # the command answering the state of cycle k acts over [t_k+d, t_k+d+1]
    mode: lockstep           # lockstep | realtime
    seed: 0
    watchdog_timeout: 0.1    # ESC sync-manager watchdog (s): no frame wrote the outputs -> SAFE-OP, 0x001B
    command_timeout: 0.01    # drive command timeout (s): no new target while enabled -> fault 0x8250
    quick_stop:
      option_code: 7         # 0x605A: 7 = torque off and brake closed at once, stay in Quick stop active
      torque_slope: 10000.0  # ramp, per mille of rated torque per second (0x6087)
    auto_enable: true
    link_encoder_resolution: 20  # link-side encoder (bits per link revolution)
    braked_joints: []
    environment:
      type: free             # free | rigid | elastic
      stiffness: 0.0         # 0: the type's nominal (rigid 1e6 N/m, elastic 5e3 N/m)
      damping: 0.0
      gap: 0.001             # surface below the tool at the initial pose (m)
    initial_positions: [0.0, -0.6, 0.0, 1.2, 0.0, -1.3416, 0.0]
    lockstep_timeout: 1.0    # wall-clock wait for a cycle's commands before the frame is lost
    recorder_max_lag: 0.5    # lock-step holds the bus while the recorder is this far behind (s)
    diagnostics_period: 0.1
    fault:
      stop_all_on_fault: true  # one drive faults -> every other drive quick-stops (brakes)
      frame_loss: 0.0
      extra_sensor_noise: 0.0
      dropout_joint: ''
      dropout_time: 0.0
