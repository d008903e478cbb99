"""`python -m uav_rl.ros2 sim|pilot|dds-config` (`uav_rl.ros2.cli`)."""

from uav_rl.ros2.cli import main

if __name__ == "__main__":
    main()
