"""LaserScan to convex obstacle polygons.

The core (no ROS): `pipeline.ScanToPolygons` with `params.PerceptionParams`; the node:
`perception_node` (console script `scan_to_polygons`). Figures and timings: nmpcb_evaluation.
"""
