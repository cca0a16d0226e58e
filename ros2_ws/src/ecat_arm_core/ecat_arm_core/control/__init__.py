"""Joint torque control (paper §3): Han's tracking differentiator, extended state observers, the
PD-ADRC cascade and the DLR, TDC, ADRC and PID baselines, their default tuning, the registry of
the laws and their parameters (:mod:`ecat_arm_core.control.registry`), and the
:class:`~ecat_arm_core.control.servo.TorqueServo` that runs one of them per joint."""
