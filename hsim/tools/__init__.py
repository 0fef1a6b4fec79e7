"""What the user's commands call beyond running episodes: inspect, report, robustness, calibrate, scene info, the
Foxglove layout, success rates and plots.
"""
