# Joint torque servos: plant knowledge from the actuator table (DESIGN.md §3) and the
# default gains of ecat_arm_core.control.tuning at h = 1 ms (tests/core/test_servo.py
# checks that the two agree). Every other controller's gains are here too, so
# `controller` can be switched live.
joint1_torque_servo:
  ros__parameters:
    joint: joint1
    controller: pd_adrc
    dm_hat: 3.3
    km_hat: 20000.0
    tau_limit: 320.0
    h0: 0.0015
    r0: 3878790.0
    w0: 1000.0
    wc: 60.0
    kd: 0.0002
    kp: 0.01875
    use_vff: true
    adrc_wc: 130.0
    adrc_w0: 390.0
    K_T: 25.4
    D_S: 0.0924
    M: 4.125e-05
    K_P: 900.0
    K_D: 60.0
    pid_kp: 13.85
    pid_kd: 0.0693
    pid_ki: 222.75
joint2_torque_servo:
  ros__parameters:
    joint: joint2
    controller: pd_adrc
    dm_hat: 3.3
    km_hat: 20000.0
    tau_limit: 320.0
    h0: 0.0015
    r0: 3878790.0
    w0: 1000.0
    wc: 60.0
    kd: 0.0002
    kp: 0.01875
    use_vff: true
    adrc_wc: 130.0
    adrc_w0: 390.0
    K_T: 25.4
    D_S: 0.0924
    M: 4.125e-05
    K_P: 900.0
    K_D: 60.0
    pid_kp: 13.85
    pid_kd: 0.0693
    pid_ki: 222.75
joint3_torque_servo:
  ros__parameters:
    joint: joint3
    controller: pd_adrc
    dm_hat: 1.8
    km_hat: 12000.0
    tau_limit: 176.0
    h0: 0.0015
    r0: 2346670.0
    w0: 1000.0
    wc: 60.0
    kd: 0.000333333
    kp: 0.03125
    use_vff: true
    adrc_wc: 130.0
    adrc_w0: 390.0
    K_T: 23.0
    D_S: 0.084
    M: 3.75e-05
    K_P: 900.0
    K_D: 60.0
    pid_kp: 12.5
    pid_kd: 0.063
    pid_ki: 202.5
joint4_torque_servo:
  ros__parameters:
    joint: joint4
    controller: pd_adrc
    dm_hat: 1.8
    km_hat: 12000.0
    tau_limit: 176.0
    h0: 0.0015
    r0: 2346670.0
    w0: 1000.0
    wc: 60.0
    kd: 0.000333333
    kp: 0.03125
    use_vff: true
    adrc_wc: 130.0
    adrc_w0: 390.0
    K_T: 23.0
    D_S: 0.084
    M: 3.75e-05
    K_P: 900.0
    K_D: 60.0
    pid_kp: 12.5
    pid_kd: 0.063
    pid_ki: 202.5
joint5_torque_servo:
  ros__parameters:
    joint: joint5
    controller: pd_adrc
    dm_hat: 1.34
    km_hat: 8000.0
    tau_limit: 110.0
    h0: 0.0015
    r0: 1313430.0
    w0: 1000.0
    wc: 60.0
    kd: 0.0005
    kp: 0.046875
    use_vff: true
    adrc_wc: 130.0
    adrc_w0: 390.0
    K_T: 25.8
    D_S: 0.0938
    M: 4.1875e-05
    K_P: 900.0
    K_D: 60.0
    pid_kp: 14.075
    pid_kd: 0.07035
    pid_ki: 226.125
joint6_torque_servo:
  ros__parameters:
    joint: joint6
    controller: pd_adrc
    dm_hat: 0.17
    km_hat: 3000.0
    tau_limit: 40.0
    h0: 0.0015
    r0: 1411760.0
    w0: 1000.0
    wc: 60.0
    kd: 0.00133333
    kp: 0.125
    use_vff: true
    adrc_wc: 130.0
    adrc_w0: 390.0
    K_T: 8.06667
    D_S: 0.0317333
    M: 1.41667e-05
    K_P: 900.0
    K_D: 60.0
    pid_kp: 4.1
    pid_kd: 0.0238
    pid_ki: 76.5
joint7_torque_servo:
  ros__parameters:
    joint: joint7
    controller: pd_adrc
    dm_hat: 0.17
    km_hat: 3000.0
    tau_limit: 40.0
    h0: 0.0015
    r0: 1411760.0
    w0: 1000.0
    wc: 60.0
    kd: 0.00133333
    kp: 0.125
    use_vff: true
    adrc_wc: 130.0
    adrc_w0: 390.0
    K_T: 8.06667
    D_S: 0.0317333
    M: 1.41667e-05
    K_P: 900.0
    K_D: 60.0
    pid_kp: 4.1
    pid_kd: 0.0238
    pid_ki: 76.5
