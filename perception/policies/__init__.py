"""Perception policies: observations to decisions (SEA Net's, the Transporter baseline's).
"""
