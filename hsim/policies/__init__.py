"""Perception policies by name: the registry, the oracle and the checkpoints they load."""

from hsim.policies.registry import POLICIES, LoadedPolicy, PolicyEntry, checkpoint_for, load_policy, policy_entry

__all__ = ["POLICIES", "LoadedPolicy", "PolicyEntry", "checkpoint_for", "load_policy", "policy_entry"]
