"""A safety filter between any policy and the airframe: a backup-maneuver shield on the beams.

The UAV cannot stop (at least ``v_min``, yaw rate at most ``omega_max``), so slowing down is not
a safe state. The filter keeps the command a policy proposes whenever, after it, a *backup
maneuver* (brake and turn at the full rate, left or right, for ``horizon`` seconds) still stays
clear of every obstacle the beams have seen; otherwise it sends the command nearest to the
proposal, on the straight line from it to a backup, that keeps one backup clear; with none, the
backup that meets the fewest seen obstacle points. This is the discrete form of a backup control
barrier function (Gurriet et al. 2020; Chen et al. 2021, "backup CBF" for systems that cannot
stop) and of a shield (Alshiekh et al. 2018): docs/model.md §10 gives the model and its numbers.

What the filter knows is what the onboard computer has: the observation vector (own speed,
the beam ranges) and the commands it sent itself. It keeps, per world, the obstacle points of
the last ``memory`` steps in a frame of its own dead reckoning (speed observed, heading from
the yaw rate its commands produce through the airframe model), never the world's state.

Each seen return at range d on beam angle b is taken as the near edge of a disc of radius
``assumed_radius`` whose centre lies on the beam, d + assumed_radius away; a backup is unsafe
when it passes within ``assumed_radius + margin`` of such a centre. The backup paths are
computed once, when the filter is built, as a table of the cells they sweep (per speed and
yaw-rate state, in the body frame); a step is a handful of array lookups, batched over worlds.
One world (the onboard computer's case) takes a fast path with the same results bit for bit:
Python floats for its scalars and for the check of the proposed command, the remembered points
only where the beams saw something, NumPy for the search among the other candidate commands
(:meth:`SafetyFilter._step_one`); or, with ``kernel="numba"`` (the ``fast`` extra), the same
step compiled, with the same results bit for bit (:mod:`uavtrack.safety.compiled`).

NumPy only (no torch, no training code): the onboard runtime (:mod:`uavtrack.onboard`) uses it
as it is, with the parameters an exported card carries (:meth:`SafetyFilter.to_card`).

The package, one part per module: ``config.py`` the parameters (the ``[safety]`` table),
``model.py`` the airframe and the backup maneuvers' table, ``filter.py`` the batched filter
(the reference step), ``one_world.py`` its single-world fast path, ``compiled.py`` the kernels
of that path and ``kernel_numba.py`` the numba one (imported only when asked for).
"""

from uavtrack.safety.config import SafetyConfig, safety_config
from uavtrack.safety.filter import CARD_FORMAT, SafetyFilter
from uavtrack.safety.model import Airframe, backup_table

__all__ = ["CARD_FORMAT", "Airframe", "SafetyConfig", "SafetyFilter", "backup_table",
           "safety_config"]
