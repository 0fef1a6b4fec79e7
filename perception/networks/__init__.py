"""The networks (torch): the hourglass backbone, SEA Net, its baselines, their losses, and the one table of models
(``models.py``, torch-free).
"""
