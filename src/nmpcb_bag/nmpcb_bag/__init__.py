"""MCAP bags as rosbag2 writes them, for users who record, replay and check runs.

Files: writing raw CDR (`writer`), reading ours and rosbag2's, damaged ones included (`reader`),
recorded QoS (`qos`), message definitions (`definitions`), timed playback (`playback`). Nodes
and tools: `recorder_node` (mcap_recorder), `replay` (mcap_replay), `check` (the offline check
of a recorded run). Only the two nodes import rclpy at module level.
"""
