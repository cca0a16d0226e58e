# Paper §5.1, Fig. 10 and Table 1 (low stiffness): joint 4 presses the tool onto a plate covered with foam
# (5e3 N/m), the other joints braked; square wave 5 <-> 25 Nm, period 2 s, three periods.
experiment:
  name: torque_step_elastic
  kind: torque_step
  description: joint 4 torque steps 5 <-> 25 Nm against a foam-covered plate
  duration: 6.5
  seed: 1
  joint: joint4
  controller: pd_adrc
  nodes: [hardware, joint4_torque_servo, reference, recorder]
  info: {low: 5.0, high: 25.0, period: 2.0}
parameters:
  hardware:
    ros__parameters:
      environment: {type: elastic}
      braked_joints: [joint1, joint2, joint3, joint5, joint6, joint7]
  reference:
    ros__parameters: {joint: joint4, waveform: square, low: 5.0, high: 25.0, period: 2.0}
