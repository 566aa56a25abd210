"""How nmpcb is measured and tested.

The in-process closed loop (`closed_loop`), the benchmarks (`bench.*`), the expert's training
data (`expert`, `dataset`), recorded LiDAR for tests and figures (`recorded`,
`perception_figures`) and the integration-test harness (`testing`).
"""
