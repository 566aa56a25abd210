# The robot image (arm64: Jetson, Raspberry Pi 5, ...): ROS 2 Jazzy ros-base, the nmpcb workspace
# built with colcon, and the Python packages apt does not provide. From the repository root:
#   docker buildx build --platform linux/arm64 -f docker/robot.Dockerfile -t nmpcb-robot .
# Run with the host's network so the drivers' topics reach it (see docs/robot.md):
#   docker run --rm -it --network host --ipc host -e ROS_DOMAIN_ID=7 nmpcb-robot
FROM --platform=linux/arm64 ros:jazzy-ros-base-noble

# ackermann_msgs: `drive` for F1TENTH/VESC-style drivers (ackermann_adapter, mpc_controller).
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3-pip ros-jazzy-ackermann-msgs \
 && rm -rf /var/lib/apt/lists/*

# pip into the system Python (--break-system-packages), not a venv: colcon, `ros2 launch` and the
# installed node scripts (#!/usr/bin/python3) all run /usr/bin/python3, which must see rclpy (apt)
# and these alike. pip writes to /usr/local; --ignore-installed keeps it from trying to remove
# apt's older numpy, which it cannot. Versions as in requirements.txt.
# torch from PyTorch's CPU index: PyPI's aarch64 torch 2.13.0 is a CUDA 13 build (GBs of CUDA
# libraries, and of no use on a Jetson's integrated GPU).
RUN pip install --no-cache-dir --break-system-packages \
        --index-url https://download.pytorch.org/whl/cpu torch==2.13.0 \
 && pip install --no-cache-dir --break-system-packages --ignore-installed \
        numpy==2.4.6 casadi==3.8.2 matplotlib==3.11.2 \
        mcap==1.6.0 mcap-ros2-support==0.6.0 foxglove-sdk==0.30.3

# config/ is where src/nmpcb_bringup/config links to.
WORKDIR /ws
COPY config/ config/
COPY src/ src/
RUN . /opt/ros/jazzy/setup.sh && colcon build --base-paths src --event-handlers console_direct-

COPY docker/entrypoint.sh /ws/entrypoint.sh
ENTRYPOINT ["/ws/entrypoint.sh"]
CMD ["ros2", "launch", "nmpcb_bringup", "robot.launch.py"]
