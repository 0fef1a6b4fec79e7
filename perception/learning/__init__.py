"""Training: the training loop and checkpoints, training on a task's demonstrations, its settings and resumable
state, the device.
"""
