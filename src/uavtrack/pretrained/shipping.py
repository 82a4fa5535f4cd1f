"""Make a shipped policy from a finished run: moved to :mod:`uavtrack.policies.shipping`; its
names, as before."""

from uavtrack.policies.shipping import main, ship

__all__ = ["main", "ship"]
