"""Policies: the one interface every actor implements, and how to load them."""

from cf_overtake.policies.base import Policy, PolicyDiagnostics
from cf_overtake.policies.registry import load_policy

__all__ = ["Policy", "PolicyDiagnostics", "load_policy"]
