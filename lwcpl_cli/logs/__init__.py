"""Reading and writing robot logs (MCAP, ROS 1 bags, ROS 2 bags)."""
