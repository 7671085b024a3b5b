"""Process launcher of gw-pointing runs (no rclpy): run specs and the supervisor."""
