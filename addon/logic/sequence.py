# SPDX-License-Identifier: GPL-3.0-or-later
"""Which step of a mesh time series an object shows at a frame."""


def step_for_frame(frame: int, frame_start: int, count: int) -> int:
    """The step of a series of ``count`` steps shown at ``frame`` when its first step is at
    ``frame_start``: one step per frame, held at either end (as Blender's volume sequences in their
    Extend mode)."""
    if count < 1:
        raise ValueError("a series has at least one step")
    return min(max(int(frame) - int(frame_start), 0), count - 1)
