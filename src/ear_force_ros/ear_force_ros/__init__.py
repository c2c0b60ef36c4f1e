"""The rclpy plumbing every node of the graph uses (:mod:`ear_force_ros.wiring`).

Kept apart from ear_force_common, which is pure Python (numpy at most): the cores and the offline tools
(force_analysis) import ear_force_common and never rclpy.
"""
