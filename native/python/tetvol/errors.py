# SPDX-License-Identifier: GPL-3.0-or-later
"""Exceptions raised by tetvol.

Every error about bad input derives from both :class:`TetvolError` and
:class:`ValueError`, so callers can catch either. The native core raises the
same classes (the bindings map each native error kind to one of them).
"""


class TetvolError(Exception):
    """Base class of every error tetvol raises on purpose."""


class InvalidArgumentError(TetvolError, ValueError):
    """An argument has the wrong type, shape, size or value."""


class MeshError(TetvolError, ValueError):
    """The mesh cannot be used as given."""


class NonFiniteError(MeshError):
    """NaN or infinity in coordinates or scalars."""


class IndexOutOfRangeError(MeshError):
    """A cell refers to a point that does not exist."""


class RepeatedVertexError(MeshError):
    """A tetrahedron uses the same vertex twice."""


class NonManifoldError(MeshError):
    """A face is shared by more than two tetrahedra."""


class UnsupportedCellError(MeshError):
    """A cell type that cannot be split into tetrahedra."""


class FileFormatError(TetvolError, ValueError):
    """A file could not be read as the format it claims to be."""


class NoVolumeCellsError(FileFormatError):
    """A file holds surfaces, lines or points only: nothing a volume renderer can show."""


class BackendUnavailableError(TetvolError, RuntimeError):
    """The requested backend is not compiled in or cannot run here, or its device failed."""


class CancelledError(TetvolError):
    """Work stopped because the caller asked it to."""


class MemoryBudgetError(TetvolError, MemoryError):
    """The work would take more memory than its budget (``max_memory``); nothing was allocated for it."""


class InternalError(TetvolError, RuntimeError):
    """A bug in tetvol: an internal invariant failed."""


class IncompleteImageWarning(UserWarning):
    """The image was rendered, but some of it is not the whole scene (a ray met more volumes at once
    than it can walk; the stats say how many)."""


__all__ = [
    "TetvolError",
    "InvalidArgumentError",
    "MeshError",
    "NonFiniteError",
    "IndexOutOfRangeError",
    "RepeatedVertexError",
    "NonManifoldError",
    "UnsupportedCellError",
    "FileFormatError",
    "NoVolumeCellsError",
    "BackendUnavailableError",
    "CancelledError",
    "MemoryBudgetError",
    "InternalError",
    "IncompleteImageWarning",
]
