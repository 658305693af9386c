# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender entry point of the tetvol extension: everything lives in addon/."""
# Blender imports this file as the package bl_ext.<repo>.tetvol. pytest imports it too, as the
# package above tests/; when the checkout's folder name is not a Python identifier (a mktemp
# folder, "tetvol-main") it has no parent package, and there is nothing to delegate to.
if __package__:
    from .addon import register, unregister  # noqa: F401
