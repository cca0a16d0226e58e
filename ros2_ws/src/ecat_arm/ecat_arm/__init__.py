"""ecat_arm: ROS 2 nodes, launcher and command line of the emulated EtherCAT torque-controlled arm."""
