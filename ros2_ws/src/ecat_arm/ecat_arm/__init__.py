"""ecat_arm: ROS 2 nodes, launcher and CLI of the emulated EtherCAT torque-controlled arm."""
