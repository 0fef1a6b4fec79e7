"""The task and its world as data: the task file, where a reset puts things, scene randomisation, frames, faults,
pixels to 3D, and ground truth (for logs, rules and diagnosis only).
"""
