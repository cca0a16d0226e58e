# ecat_arm on a full ROS 2 Jazzy install: ros2 run / ros2 launch / ros2 bag work on its bags.
#   docker build -t ecat_arm .
#   docker run --rm -it ecat_arm ros2 launch ecat_arm ecat_arm.launch.py experiment:=torque_step_rigid
#   docker run --rm -it -v "$PWD/bags:/ecat_arm/bags" ecat_arm ecat-arm bench table1
FROM ros:jazzy-ros-base

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip python3-numpy python3-scipy python3-yaml python3-matplotlib \
        ros-jazzy-pinocchio ros-jazzy-rmw-fastrtps-cpp ros-jazzy-rosbag2-storage-mcap iproute2 \
    && rm -rf /var/lib/apt/lists/*
# What Ubuntu/ROS do not package, at the versions pinned in requirements.txt.
RUN pip3 install --no-cache-dir --break-system-packages \
        pybullet==3.2.7 mcap==1.6.0 mcap-ros2-support==0.6.0 control==0.10.2 \
        numba==0.68.1 foxglove-sdk==0.30.3 websockets==17.4 ray==2.60.0 optuna==5.0.0 \
        pysoem==1.1.13

WORKDIR /ecat_arm
COPY . .
RUN . /opt/ros/jazzy/setup.sh && cd ros2_ws && colcon build

ENV RMW_IMPLEMENTATION=rmw_fastrtps_cpp ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
RUN printf '#!/bin/bash\nset -e\nsource /opt/ros/jazzy/setup.bash\nsource /ecat_arm/ros2_ws/install/setup.bash\nexec "$@"\n' \
        > /entrypoint.sh && chmod +x /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["bash"]
