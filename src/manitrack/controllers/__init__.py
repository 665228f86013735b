"""Tracking laws. Importing the package registers every law in ``joint.CONTROLLERS``."""

from manitrack.controllers import joint  # noqa: F401  (joint.py registers task_space.py's law)
