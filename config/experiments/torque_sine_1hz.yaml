# Paper §5.1, Fig. 11 right: joint 4 tracks 25 +- 20 Nm at 1 Hz on the foam (five periods).
experiment:
  name: torque_sine_1hz
  kind: harmonic
  description: joint 4 sine 25 +- 20 Nm at 1 Hz against a foam-covered plate
  duration: 5.0
  seed: 1
  joint: joint4
  controller: pd_adrc
  nodes: [hardware, joint4_torque_servo, reference, recorder]
  info: {offset: 25.0, amplitude: 20.0, frequency: 1.0}
parameters:
  hardware:
    ros__parameters:
      environment: {type: elastic}
      braked_joints: [joint1, joint2, joint3, joint5, joint6, joint7]
  # The reference feeds its known rate forward (paper Fig. 4): v_ff = dtau_d/K_s_hat, with
  # K_s_hat the soft end of the tuning's design range, 0.05*Km = 600 Nm/rad (not a measurement:
  # the foam's is about 0.057*Km); every law gets dtau_d from its servo's reference TD.
  joint4_torque_servo:
    ros__parameters: {use_dtau_d: true}
  reference:
    ros__parameters: {joint: joint4, waveform: sine, offset: 25.0, amplitude: 20.0, frequency: 1.0,
                      series_stiffness: 600.0}
