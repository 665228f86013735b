"""One colour per control law in every plot and replay (matplotlib's tab10, colour-blind
friendly); a label that is not a law takes the next unused colour of :data:`EXTRA`.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

__all__ = ["EXTRA", "GHOST", "LAW_COLORS", "REFERENCE", "colors_for", "hex_color"]

#: RGB per law name (the names of ``--controllers``)
LAW_COLORS: dict[str, int] = {
    "augmented-pd": 0x1F77B4,  # blue
    "computed-torque": 0xFF7F0E,  # orange
    "pd-gravity": 0x2CA02C,  # green
    "adaptive-pd": 0xD62728,  # red
    "augmented-pid": 0x9467BD,  # purple
    "task-space-pd": 0x8C564B,  # brown
}
#: colours for runs that are not named after a law, in order
EXTRA: tuple[int, ...] = (0xE377C2, 0x17BECF, 0xBCBD22, 0x7F7F7F)
#: the reference (ghost robot, reference paths and triads): dark grey, never a law's colour
REFERENCE = 0x333333
GHOST = 0xF5F5F5  # the reference ghost: near-white glass, unlike any law's solid colour


def _law_of(label: str) -> str | None:
    """The law a run label names: ``"computed-torque"`` or ``"computed-torque (payload 1 kg)"``."""
    return next((name for name in sorted(LAW_COLORS, key=len, reverse=True)  # longest first
                 if label == name or label.startswith((name + " ", name + ":"))), None)


def colors_for(labels: Sequence[str]) -> list[int]:
    """RGB colour of each run label: its law's colour, else the next unused extra colour."""
    used = {LAW_COLORS[law] for law in map(_law_of, labels) if law is not None}
    spare = itertools.cycle([c for c in EXTRA if c not in used] or EXTRA)
    return [LAW_COLORS[law] if law is not None else next(spare) for law in map(_law_of, labels)]


def hex_color(rgb: int) -> str:
    """``0x1F77B4`` -> ``"#1f77b4"`` (matplotlib, HTML)."""
    return f"#{rgb:06x}"
