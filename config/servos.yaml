# Joint torque servos: plant knowledge from the actuator table (docs/design.md §3) and the
# default gains of ecat_arm_core.control.tuning at h = 1 ms (tests/core/test_servo.py
# checks that the two agree). Every other controller's gains are here too, so
# `controller` can be switched live.
# Parameters named per law: td.* (the tracking differentiator, every law), pd_adrc.*, adrc.*,
# dlr.*, tdc.*, pid.* (docs/controllers.md has the table).
joint1_torque_servo:
  ros__parameters:
    joint: joint1
    controller: pd_adrc
    dm_hat: 3.3
    km_hat: 20000.0
    tau_limit: 320.0
    td:
      h0: 0.0015
      r0: 3878790.0
    pd_adrc:
      w0: 1000.0
      wc: 60.883
      kd: 0.000344296
      kp: 0.0179787
      use_vff: true
    adrc:
      wc: 30.0
      w0: 180.0
    dlr:
      k_t: 25.4
      d_s: 0.132
    tdc:
      m: 1.65e-05
      k_p: 900.0
      k_d: 60.0
    pid:
      kp: 13.85
      kd: 0.1386
      ki: 89.1
joint2_torque_servo:
  ros__parameters:
    joint: joint2
    controller: pd_adrc
    dm_hat: 3.3
    km_hat: 20000.0
    tau_limit: 320.0
    td:
      h0: 0.0015
      r0: 3878790.0
    pd_adrc:
      w0: 1000.0
      wc: 60.883
      kd: 0.000344296
      kp: 0.0179787
      use_vff: true
    adrc:
      wc: 30.0
      w0: 180.0
    dlr:
      k_t: 25.4
      d_s: 0.132
    tdc:
      m: 1.65e-05
      k_p: 900.0
      k_d: 60.0
    pid:
      kp: 13.85
      kd: 0.1386
      ki: 89.1
joint3_torque_servo:
  ros__parameters:
    joint: joint3
    controller: pd_adrc
    dm_hat: 1.8
    km_hat: 12000.0
    tau_limit: 176.0
    td:
      h0: 0.0015
      r0: 2346670.0
    pd_adrc:
      w0: 1000.0
      wc: 60.883
      kd: 0.000573826
      kp: 0.0299644
      use_vff: true
    adrc:
      wc: 30.0
      w0: 180.0
    dlr:
      k_t: 23.0
      d_s: 0.12
    tdc:
      m: 1.5e-05
      k_p: 900.0
      k_d: 60.0
    pid:
      kp: 12.5
      kd: 0.126
      ki: 81.0
joint4_torque_servo:
  ros__parameters:
    joint: joint4
    controller: pd_adrc
    dm_hat: 1.8
    km_hat: 12000.0
    tau_limit: 176.0
    td:
      h0: 0.0015
      r0: 2346670.0
    pd_adrc:
      w0: 1000.0
      wc: 60.883
      kd: 0.000573826
      kp: 0.0299644
      use_vff: true
    adrc:
      wc: 30.0
      w0: 180.0
    dlr:
      k_t: 23.0
      d_s: 0.12
    tdc:
      m: 1.5e-05
      k_p: 900.0
      k_d: 60.0
    pid:
      kp: 12.5
      kd: 0.126
      ki: 81.0
joint5_torque_servo:
  ros__parameters:
    joint: joint5
    controller: pd_adrc
    dm_hat: 1.34
    km_hat: 8000.0
    tau_limit: 110.0
    td:
      h0: 0.0015
      r0: 1313430.0
    pd_adrc:
      w0: 1000.0
      wc: 60.883
      kd: 0.000860739
      kp: 0.0449466
      use_vff: true
    adrc:
      wc: 30.0
      w0: 180.0
    dlr:
      k_t: 25.8
      d_s: 0.134
    tdc:
      m: 1.675e-05
      k_p: 900.0
      k_d: 60.0
    pid:
      kp: 14.075
      kd: 0.1407
      ki: 90.45
joint6_torque_servo:
  ros__parameters:
    joint: joint6
    controller: pd_adrc
    dm_hat: 0.17
    km_hat: 3000.0
    tau_limit: 40.0
    td:
      h0: 0.0015
      r0: 1411760.0
    pd_adrc:
      w0: 1000.0
      wc: 60.883
      kd: 0.00229531
      kp: 0.119858
      use_vff: true
    adrc:
      wc: 30.0
      w0: 180.0
    dlr:
      k_t: 8.06667
      d_s: 0.0453333
    tdc:
      m: 5.66667e-06
      k_p: 900.0
      k_d: 60.0
    pid:
      kp: 4.1
      kd: 0.0476
      ki: 30.6
joint7_torque_servo:
  ros__parameters:
    joint: joint7
    controller: pd_adrc
    dm_hat: 0.17
    km_hat: 3000.0
    tau_limit: 40.0
    td:
      h0: 0.0015
      r0: 1411760.0
    pd_adrc:
      w0: 1000.0
      wc: 60.883
      kd: 0.00229531
      kp: 0.119858
      use_vff: true
    adrc:
      wc: 30.0
      w0: 180.0
    dlr:
      k_t: 8.06667
      d_s: 0.0453333
    tdc:
      m: 5.66667e-06
      k_p: 900.0
      k_d: 60.0
    pid:
      kp: 4.1
      kd: 0.0476
      ki: 30.6
