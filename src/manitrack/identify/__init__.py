"""System identification of an arm from a joint torque log (``manitrack identify``).

:func:`read_log` reads a log, :func:`identify` estimates physically consistent parameters
(:class:`Options` says which), :func:`design_excitation` designs the motion to record, and
:mod:`manitrack.identify.output` writes the results folder. The method and what it cannot
identify: docs/identify.md.
"""

from manitrack.identify.design import design_excitation
from manitrack.identify.log import JointLog, read_log
from manitrack.identify.pipeline import Identification, Options, identify

__all__ = ["Identification", "JointLog", "Options", "design_excitation", "identify",
           "read_log"]
