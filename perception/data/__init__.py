"""Keypoint datasets: the dataset type, the thesis's synthetic sets, demonstrations' sub-task segmentation, and the
pick metrics.
"""
