"""ecat_arm_core: the pure-Python core of ecat_arm (imports no rclpy).

Plant (flexible-joint actuators, friction, PyBullet arm and world), CiA 402 drives and the
EtherCAT process-data image, joint torque controllers, the impedance law, signals and metrics.
"""
