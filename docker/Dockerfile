# Stock ROS 2 Jazzy image: the same three ament_python packages built by colcon,
# run with the real ros2cli. Not buildable on the project's CI machines (no
# Docker engine there); see README "Docker".
FROM ros:jazzy-ros-base

ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    PIP_BREAK_SYSTEM_PACKAGES=1 \
    DEBIAN_FRONTEND=noninteractive

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip python3-numpy python3-scipy python3-yaml python3-matplotlib \
        ros-jazzy-common-interfaces python3-colcon-common-extensions \
    && rm -rf /var/lib/apt/lists/*

# torch must be a CPU build of 2.13.0 (the default Linux wheel pulls a multi-GB
# CUDA build): pass the PyTorch CPU wheel index as TORCH_INDEX_URL.
ARG TORCH_INDEX_URL
RUN test -n "$TORCH_INDEX_URL" || { echo "build with --build-arg TORCH_INDEX_URL=<PyTorch CPU wheel index>"; exit 1; } \
    && pip3 install --no-cache-dir --index-url "$TORCH_INDEX_URL" torch==2.13.0 \
    && pip3 install --no-cache-dir osqp==1.1.3 mcap==1.6.0 mcap-ros2-support==0.6.0 rosbags==0.11.9 pytest==9.2.0 foxglove-sdk==0.30.3

WORKDIR /ws
COPY src/ src/
RUN . /opt/ros/jazzy/setup.sh && colcon build --base-paths src

# `docker run IMAGE` flies the demo: ros2 run works on the colcon install.
CMD ["bash", "-c", ". /opt/ros/jazzy/setup.sh && . /ws/install/setup.sh && export AMENT_PREFIX_PATH=/ws/install/quad_common:/ws/install/quad_sim:/ws/install/traj_gen:/ws/install/nnmpc_controller:$AMENT_PREFIX_PATH && ros2 run nnmpc_controller nnmpc fly --trajectory rd1 --duration 30 --bag /ws/bags/demo.mcap"]
