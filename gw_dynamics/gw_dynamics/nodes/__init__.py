"""ROS 2 nodes of gw_dynamics (thin adapters around the numeric cores) and the shared rclpy
layer :mod:`.lockstep`."""
