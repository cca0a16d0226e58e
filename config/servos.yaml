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
      r0: 3.87879e+06
    pd_adrc:
      w0: 1000.0
      wc: 25.5842
      kd: 0.000223607
      kp: 0.00957624
      use_vff: true
    adrc:
      wc: 20.0
      w0: 1280.0
    dlr:
      k_t: 13.85
      d_s: 0.0792
    tdc:
      m: 6.6e-05
      k_p: 400.0
      k_d: 40.0
    pid:
      kp: 0.65
      kd: 0.0462
      ki: 4.95
joint2_torque_servo:
  ros__parameters:
    joint: joint2
    controller: pd_adrc
    dm_hat: 3.3
    km_hat: 20000.0
    tau_limit: 320.0
    td:
      h0: 0.0015
      r0: 3.87879e+06
    pd_adrc:
      w0: 1000.0
      wc: 25.5842
      kd: 0.000223607
      kp: 0.00957624
      use_vff: true
    adrc:
      wc: 20.0
      w0: 1280.0
    dlr:
      k_t: 13.85
      d_s: 0.0792
    tdc:
      m: 6.6e-05
      k_p: 400.0
      k_d: 40.0
    pid:
      kp: 0.65
      kd: 0.0462
      ki: 4.95
joint3_torque_servo:
  ros__parameters:
    joint: joint3
    controller: pd_adrc
    dm_hat: 1.8
    km_hat: 12000.0
    tau_limit: 176.0
    td:
      h0: 0.0015
      r0: 2.34667e+06
    pd_adrc:
      w0: 1000.0
      wc: 25.5842
      kd: 0.000372678
      kp: 0.0159604
      use_vff: true
    adrc:
      wc: 20.0
      w0: 1280.0
    dlr:
      k_t: 12.5
      d_s: 0.072
    tdc:
      m: 6.0e-05
      k_p: 400.0
      k_d: 40.0
    pid:
      kp: 0.5
      kd: 0.042
      ki: 4.5
joint4_torque_servo:
  ros__parameters:
    joint: joint4
    controller: pd_adrc
    dm_hat: 1.8
    km_hat: 12000.0
    tau_limit: 176.0
    td:
      h0: 0.0015
      r0: 2.34667e+06
    pd_adrc:
      w0: 1000.0
      wc: 25.5842
      kd: 0.000372678
      kp: 0.0159604
      use_vff: true
    adrc:
      wc: 20.0
      w0: 1280.0
    dlr:
      k_t: 12.5
      d_s: 0.072
    tdc:
      m: 6.0e-05
      k_p: 400.0
      k_d: 40.0
    pid:
      kp: 0.5
      kd: 0.042
      ki: 4.5
joint5_torque_servo:
  ros__parameters:
    joint: joint5
    controller: pd_adrc
    dm_hat: 1.34
    km_hat: 8000.0
    tau_limit: 110.0
    td:
      h0: 0.0015
      r0: 1.31343e+06
    pd_adrc:
      w0: 1000.0
      wc: 25.5842
      kd: 0.000559017
      kp: 0.0239406
      use_vff: true
    adrc:
      wc: 20.0
      w0: 1280.0
    dlr:
      k_t: 14.075
      d_s: 0.0804
    tdc:
      m: 6.7e-05
      k_p: 400.0
      k_d: 40.0
    pid:
      kp: 0.675
      kd: 0.0469
      ki: 5.025
joint6_torque_servo:
  ros__parameters:
    joint: joint6
    controller: pd_adrc
    dm_hat: 0.17
    km_hat: 3000.0
    tau_limit: 40.0
    td:
      h0: 0.0015
      r0: 1.41176e+06
    pd_adrc:
      w0: 1000.0
      wc: 25.5842
      kd: 0.00149071
      kp: 0.0638416
      use_vff: true
    adrc:
      wc: 20.0
      w0: 1280.0
    dlr:
      k_t: 4.1
      d_s: 0.0272
    tdc:
      m: 2.26667e-05
      k_p: 400.0
      k_d: 40.0
    pid:
      kp: 0.0
      kd: 0.0158667
      ki: 3.0
joint7_torque_servo:
  ros__parameters:
    joint: joint7
    controller: pd_adrc
    dm_hat: 0.17
    km_hat: 3000.0
    tau_limit: 40.0
    td:
      h0: 0.0015
      r0: 1.41176e+06
    pd_adrc:
      w0: 1000.0
      wc: 25.5842
      kd: 0.00149071
      kp: 0.0638416
      use_vff: true
    adrc:
      wc: 20.0
      w0: 1280.0
    dlr:
      k_t: 4.1
      d_s: 0.0272
    tdc:
      m: 2.26667e-05
      k_p: 400.0
      k_d: 40.0
    pid:
      kp: 0.0
      kd: 0.0158667
      ki: 3.0
