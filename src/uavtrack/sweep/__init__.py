"""Sweeps over world, learner, training and curriculum settings on Ray Tune (docs/sweeps.md).

``uavtrack sweep SWEEP.toml`` reads a sweep file (uavtrack.sweep.spec), packs its
configurations into seed-batched groups, runs one Ray Tune trial per group
(uavtrack.sweep.driver, each trial an ordinary run directory: uavtrack.sweep.trial), and writes
the results table and figures (uavtrack.sweep.results). Ray is an optional extra
(``pip install 'uavtrack[sweep]'``); only the driver and its Tune modules import it.
"""

from uavtrack.sweep.spec import SweepError, SweepPlan, load_sweep, parse_sweep

__all__ = ["SweepError", "SweepPlan", "load_sweep", "parse_sweep"]
