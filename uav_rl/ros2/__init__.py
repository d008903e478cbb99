"""Fly it from ROS 2: the env and a trained policy as ROS 2 participants over DDS, with no ROS
install (the Cyclone DDS Python binding, `pip install -e ".[ros2]"`).

    python -m uav_rl.ros2 sim                     # terminal 1: the simulator
    python -m uav_rl.ros2 pilot pretrained:fast   # terminal 2: the policy

As the paper's setup has Gazebo, ROS and Gym talk: the sim publishes what the quad senses
(sensor_msgs/Image depth, nav_msgs/Odometry, the goal as geometry_msgs/PoseStamped, the
obstacles as visualization_msgs/MarkerArray, episode events, /clock) and flies the
geometry_msgs/Twist velocity commands it receives; the pilot turns what it receives into the
policy's observation and publishes the chosen action. Modules: `messages` (the ROS 2 types and
topics; importable without starting DDS), `transport` (the loopback-only participant and QoS),
`convert` (arrays <-> messages), `command` (a step under a continuous command), `sim`, `pilot`,
`cli`. docs/ros2.md has the topics, frames, QoS and rates.
"""
