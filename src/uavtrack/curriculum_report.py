"""The report of a curriculum run: moved to :mod:`uavtrack.experiments.report`."""

from uavtrack.experiments.report import curriculum_report

__all__ = ["curriculum_report"]
