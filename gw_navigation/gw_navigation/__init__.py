"""gw_navigation: navigation and guidance of one spacecraft.

Numeric cores (no middleware): ``estimators`` (attitude estimation), ``guidance`` (desired
attitude, pointing error, point-ahead angles). ROS 2 adapter: ``navigation_node``.
"""
