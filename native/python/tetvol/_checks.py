# SPDX-License-Identifier: GPL-3.0-or-later
"""Argument checks shared by the API, the readers and the command line.

Each check names the argument in its error and raises a :mod:`tetvol.errors`
class, never the TypeError or ValueError of a failed conversion. They refuse
rather than convert: ``float("40")`` and ``float(True)`` would quietly accept
a string or a boolean where a JSON file or a caller gave the wrong type.
"""
from __future__ import annotations

import math
import numbers
import os
import stat
from pathlib import Path

import numpy as np

from .errors import InvalidArgumentError

def real(value, name: str) -> float:
    """``value`` as a float: a Python or NumPy real number, not a bool or a string."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InvalidArgumentError(f"{name}: expected a number, got {value!r}")
    try:
        return float(value)
    except OverflowError:  # an int beyond float range
        raise InvalidArgumentError(f"{name}: {value} is too large") from None


def finite(value, name: str) -> float:
    x = real(value, name)
    if not math.isfinite(x):
        raise InvalidArgumentError(f"{name}: {x} is not finite")
    return x


def integer(value, name: str) -> int:
    """A Python or NumPy integer, not a bool (which is an int in Python) or a float."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise InvalidArgumentError(f"{name}: expected an integer, got {value!r}")
    return int(value)


def thread_count(value, name: str = "threads") -> int:
    """A thread request as the core takes it: an integer from 0 (one per hardware thread) to the
    core's limit; above the hardware thread count it runs on that many threads (the core's rule)."""
    from . import _core
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) \
            or not 0 <= value <= _core.MAX_THREADS:
        raise InvalidArgumentError(f"{name} must be an integer in [0, {_core.MAX_THREADS}] (0: all cores), got "
                                   f"{value!r}")
    return int(value)


def flag(value, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidArgumentError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def real_array(value, name: str, what: str = "an array of numbers") -> np.ndarray:
    """``value`` as a float64 array: integers or floats, not booleans, strings or complex numbers
    (whose imaginary part a conversion would drop)."""
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting, or an object NumPy cannot read
        raise InvalidArgumentError(f"{name}: expected {what}, got {value!r}") from None
    if array.dtype.kind not in "fiu":
        kind = {"c": "complex numbers", "b": "booleans", "U": "strings", "S": "bytes"}.get(array.dtype.kind,
                                                                                         f"dtype {array.dtype}")
        raise InvalidArgumentError(f"{name}: expected {what}, got {kind}")
    return array.astype(np.float64)


def finite_vector(value, name: str, length: int) -> np.ndarray:
    """``length`` finite numbers (a list, tuple or array) as float64."""
    what = f"{name}: expected {length} finite numbers, got {value!r}"
    if isinstance(value, (list, tuple)) and any(isinstance(x, (bool, np.bool_)) for x in value):
        raise InvalidArgumentError(what)
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting, or an object NumPy cannot read
        raise InvalidArgumentError(what) from None
    if array.dtype.kind not in "fiu" or array.shape != (length,):
        raise InvalidArgumentError(what)
    array = array.astype(np.float64)
    if not np.all(np.isfinite(array)):
        raise InvalidArgumentError(what)
    return array


def path_argument(value, name: str) -> Path:
    try:
        path = Path(os.fspath(value))
    except TypeError:
        raise InvalidArgumentError(f"{name}: expected a file path, got {value!r}") from None
    if "\x00" in str(path):  # the system calls refuse it (Python's ValueError)
        raise InvalidArgumentError(f"{name}: the path {str(path)!r} contains a NUL byte")
    return path


def regular_file(path: Path, error=InvalidArgumentError, role: str = "") -> Path:
    """``path`` if it is a regular file (or a link to one); otherwise ``error`` saying what it is, and
    the ``role`` of the file when there are several.

    Decided by stat, which never opens the file: opening a FIFO for reading
    blocks until a writer comes, and a directory or a device is not a file.
    """
    which = f" ({role})" if role else ""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise error(f"{path}: no such file{which}") from None
    except NotADirectoryError:
        raise error(f"{path}: no such file{which}; a part of the path is not a directory") from None
    except OSError as failure:
        raise error(f"{path}: cannot be examined{which} ({failure.strerror or failure})") from None
    if stat.S_ISREG(mode):
        return path
    kinds = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
             (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))
    kind = next((text for test, text in kinds if test(mode)), "a special file")
    raise error(f"{path}: is {kind}, not a regular file{which}")
