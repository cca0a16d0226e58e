# Paper §5.2, Fig. 13 and Table 2: torque-based impedance control with joints 2, 4, 6 (the others
# braked); the tool presses on the foam with f_zd = -20 N and moves 100 mm along x and back in
# about 24 s (after a 2 s approach and 3 s of settling).
experiment:
  name: polishing
  kind: polishing
  description: impedance control on joints 2, 4, 6, polishing stroke on the foam at -20 N
  duration: 29.0
  seed: 1
  controller: pd_adrc
  nodes: [hardware, joint2_torque_servo, joint4_torque_servo, joint6_torque_servo, impedance,
          recorder]
  info: {fz_desired: -20.0, amplitude: 0.1}
parameters:
  hardware:
    ros__parameters:
      environment: {type: elastic}
      braked_joints: [joint1, joint3, joint5, joint7]
