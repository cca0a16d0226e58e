# Table 2's polishing run (polishing.yaml) with the force correction on: the contact force
# estimated from the joint torque sensors slowly corrects z_r of eq. (30), so the calibration
# errors of x_e, k_e and the model (ecat_arm_core/calibration.py) do not bias F_z. The F/T sensor
# stays a monitor. Reported beside `polishing`, the paper's open-loop law.
experiment:
  name: polishing_force_corrected
  kind: polishing
  description: polishing as in Table 2, z_r corrected by the joint-torque force estimate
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
  impedance:
    ros__parameters:
      force: {correction: {enabled: true}}
