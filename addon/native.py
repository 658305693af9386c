# SPDX-License-Identifier: GPL-3.0-or-later
"""Guarded, lazy access to the native ``tetvol`` package that the extension's wheel installs.

A missing or broken wheel must not stop the add-on from registering: panels show :func:`status`,
and operators and the engine report :class:`NativeUnavailable`'s message instead of failing.
"""
from __future__ import annotations


class NativeUnavailable(RuntimeError):
    """The tetvol native package could not be imported; the message says why."""


def load():
    """The ``tetvol`` module, or raise :class:`NativeUnavailable` naming the cause."""
    try:
        import tetvol
    except Exception as error:  # an ImportError, or an OSError from a broken shared library
        raise NativeUnavailable(
            f"the tetvol native module is not available ({type(error).__name__}: {error}); "
            "reinstall the extension for this Blender version and platform") from None
    return tetvol


def status() -> tuple:
    """(ok, message) for the UI: the native version, or why it is unavailable."""
    try:
        tetvol = load()
    except NativeUnavailable as error:
        return False, str(error)
    return True, f"tetvol {tetvol.__version__}"


def cuda_status() -> tuple:
    """(available, reason) of the CUDA backend; never raises."""
    try:
        info = load().backends()["cuda"]
    except Exception as error:
        return False, str(error)
    if info.get("available"):
        return True, str(info.get("device") or "CUDA device")
    return False, str(info.get("reason") or "CUDA backend unavailable")
