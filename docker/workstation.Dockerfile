# The workstation image (amd64): the simulated graph, as `nmpcb demo` runs it. From the
# repository root:
#   docker build --platform linux/amd64 -f docker/workstation.Dockerfile -t nmpcb-workstation .
#   docker compose -f docker/compose.yaml up      # isolated: see compose.yaml
FROM --platform=linux/amd64 ros:jazzy-ros-base-noble

RUN apt-get update \
 && apt-get install -y --no-install-recommends python3-pip ros-jazzy-ackermann-msgs \
 && rm -rf /var/lib/apt/lists/*

# As in robot.Dockerfile (one interpreter for colcon, ros2 launch and the nodes); PyPI's x86_64
# torch is a CUDA build too, so torch comes from PyTorch's CPU index (it serves 2.13.0+cpu).
RUN pip install --no-cache-dir --break-system-packages \
        --index-url https://download.pytorch.org/whl/cpu torch==2.13.0 \
 && pip install --no-cache-dir --break-system-packages --ignore-installed \
        numpy==2.4.6 casadi==3.8.2 matplotlib==3.11.2 \
        mcap==1.6.0 mcap-ros2-support==0.6.0 foxglove-sdk==0.30.3

WORKDIR /ws
COPY config/ config/
COPY src/ src/
RUN . /opt/ros/jazzy/setup.sh && colcon build --base-paths src --event-handlers console_direct-

COPY docker/entrypoint.sh /ws/entrypoint.sh
ENTRYPOINT ["/ws/entrypoint.sh"]
# Or the demo with its plots and summary: ros2 run nmpcb_bringup nmpcb demo --out /runs/demo
CMD ["ros2", "launch", "nmpcb_bringup", "sim.launch.py"]
