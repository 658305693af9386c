# SPDX-License-Identifier: GPL-3.0-or-later
"""tetvol: ray casting of tetrahedral meshes.

Isosurfaces with smooth (Green–Gauss) normals and direct volume rendering
with partial pre-integration, on a watertight tet walk. The compiled core
(``tetvol._core``) does the preprocessing and the rendering; this package
validates input, reads and writes files and offers the API below.
"""
try:
    from . import _core
except ImportError as error:  # pragma: no cover - exercised only by broken installs
    raise ImportError(
        "tetvol's compiled core (tetvol._core) could not be loaded: reinstall the package "
        f"(pip install ./native) for this Python. Cause: {error}") from error

from . import errors, progressive
from .blackbody import blackbody
from .camera import Camera
from .emission import Emission
from .errors import TetvolError
from .grid import from_grid
from .image import draw_legend, legend, write_image
from .io import load, load_plot3d, save
from .lighting import AreaLight, LitMedium, PointLight, SpotLight, SunLight, single_scattering
from .mesh import MeshReport, TetMesh
from .render import RenderResult, backends, render
from .scene import DirectionalLight, Isosurface, Scene, SceneVolume, Shading
from .series import MeshSeries, load_series
from .series_render import render_series
from .transfer import TransferFunction

__version__ = _core.__version__

__all__ = [
    "AreaLight",
    "Camera",
    "DirectionalLight",
    "Emission",
    "Isosurface",
    "LitMedium",
    "MeshReport",
    "MeshSeries",
    "PointLight",
    "RenderResult",
    "Scene",
    "SceneVolume",
    "Shading",
    "SpotLight",
    "SunLight",
    "TetMesh",
    "TetvolError",
    "TransferFunction",
    "backends",
    "blackbody",
    "draw_legend",
    "errors",
    "from_grid",
    "legend",
    "load",
    "load_plot3d",
    "load_series",
    "progressive",
    "render",
    "render_series",
    "save",
    "single_scattering",
    "write_image",
]
