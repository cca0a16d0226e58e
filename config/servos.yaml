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
    wc: 60.883
    kd: 0.000344296
    kp: 0.0179787
    use_vff: true
    adrc_wc: 30.0
    adrc_w0: 180.0
    K_T: 25.4
    D_S: 0.132
    M: 1.65e-05
    K_P: 900.0
    K_D: 60.0
    pid_kp: 13.85
    pid_kd: 0.1386
    pid_ki: 89.1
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
    wc: 60.883
    kd: 0.000344296
    kp: 0.0179787
    use_vff: true
    adrc_wc: 30.0
    adrc_w0: 180.0
    K_T: 25.4
    D_S: 0.132
    M: 1.65e-05
    K_P: 900.0
    K_D: 60.0
    pid_kp: 13.85
    pid_kd: 0.1386
    pid_ki: 89.1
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
    wc: 60.883
    kd: 0.000573826
    kp: 0.0299644
    use_vff: true
    adrc_wc: 30.0
    adrc_w0: 180.0
    K_T: 23.0
    D_S: 0.12
    M: 1.5e-05
    K_P: 900.0
    K_D: 60.0
    pid_kp: 12.5
    pid_kd: 0.126
    pid_ki: 81.0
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
    wc: 60.883
    kd: 0.000573826
    kp: 0.0299644
    use_vff: true
    adrc_wc: 30.0
    adrc_w0: 180.0
    K_T: 23.0
    D_S: 0.12
    M: 1.5e-05
    K_P: 900.0
    K_D: 60.0
    pid_kp: 12.5
    pid_kd: 0.126
    pid_ki: 81.0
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
    wc: 60.883
    kd: 0.000860739
    kp: 0.0449466
    use_vff: true
    adrc_wc: 30.0
    adrc_w0: 180.0
    K_T: 25.8
    D_S: 0.134
    M: 1.675e-05
    K_P: 900.0
    K_D: 60.0
    pid_kp: 14.075
    pid_kd: 0.1407
    pid_ki: 90.45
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
    wc: 60.883
    kd: 0.00229531
    kp: 0.119858
    use_vff: true
    adrc_wc: 30.0
    adrc_w0: 180.0
    K_T: 8.06667
    D_S: 0.0453333
    M: 5.66667e-06
    K_P: 900.0
    K_D: 60.0
    pid_kp: 4.1
    pid_kd: 0.0476
    pid_ki: 30.6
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
    wc: 60.883
    kd: 0.00229531
    kp: 0.119858
    use_vff: true
    adrc_wc: 30.0
    adrc_w0: 180.0
    K_T: 8.06667
    D_S: 0.0453333
    M: 5.66667e-06
    K_P: 900.0
    K_D: 60.0
    pid_kp: 4.1
    pid_kd: 0.0476
    pid_ki: 30.6
