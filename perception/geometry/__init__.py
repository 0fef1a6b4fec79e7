"""Cameras and space: the camera model, calibration, back-projection's depth sampling, heightmaps and views,
keypoints read together, fixture faces fitted to depth.
"""
