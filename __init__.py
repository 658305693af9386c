# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender entry point of the tetvol extension: everything lives in addon/."""
from .addon import register, unregister  # noqa: F401
