"""The thesis's synthetic studies, reproduced.
"""
