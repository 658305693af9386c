# SPDX-License-Identifier: GPL-3.0-or-later
"""Every PropertyGroup of the add-on, registered here and nowhere else.

``Scene.tetvol`` (:class:`TETVOL_RenderSettings`) holds the transfer function, isosurfaces, shading,
quality and backend; ``Volume.tetvol`` (:class:`TETVOL_VolumeSettings`) the grid choice of one volume;
``Object.tetvol`` (:class:`TETVOL_ObjectSettings`) the file of an imported tetrahedral mesh; the
add-on's preferences (:class:`TETVOL_AddonPreferences`) the conversion cache's size.
"""
import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)

from .logic import conversion as conversion_logic


class TETVOL_IsosurfaceItem(bpy.types.PropertyGroup):
    enabled: BoolProperty(name="Enabled", default=True, description="Draw this surface")
    value: FloatProperty(name="Value", default=0.5, description="Scalar value of the surface")
    color: FloatVectorProperty(name="Color", subtype="COLOR", size=3, min=0.0, max=1.0, default=(0.9, 0.85, 0.7),
                               description="Colour of the surface, shaded by the lights")
    opacity: FloatProperty(name="Opacity", min=0.0, max=1.0, default=1.0, subtype="FACTOR",
                           description="How much of what lies behind the surface it hides (1: all)")


class TETVOL_RenderSettings(bpy.types.PropertyGroup):
    data_version: IntProperty(name="Data Version", default=0, options={"HIDDEN"},
                              description="The TetVol data version these settings were saved with (0: older)")
    tf_tree: PointerProperty(type=bpy.types.NodeTree, name="Transfer Function Data",
                             description="Hidden node group owning the colour ramp and the opacity curve")
    range_mode: EnumProperty(name="Data Range", default="AUTO",
                             description="The values the colour ramp and the opacity curve span", items=(
        ("AUTO", "Automatic", "The values of the rendered grids, per frame"),
        ("MANUAL", "Manual", "The range set below")))
    range_low: FloatProperty(name="Low", default=0.0, description="Value at the ramp's left end")
    range_high: FloatProperty(name="High", default=1.0, description="Value at the ramp's right end")
    density: FloatProperty(name="Density", default=1.0, min=0.0, soft_max=100.0,
                           description="How thick the volume is where the opacity curve is 1: light falls to "
                                       "37 % over 1 / Density Blender units")
    # Density's name before data version 2: presets and scripts written then set it (it stores nothing;
    # a file saved then is renamed by addon/logic/versioning.py).
    extinction_scale: FloatProperty(name="Density", options={"HIDDEN", "SKIP_SAVE"}, min=0.0,
                                    get=lambda self: self.density, set=lambda self, value: setattr(self, "density", value),
                                    description="Old name of Density")
    volume_light: EnumProperty(name="Volume Light", default="LIT", description="Where the volumes' light "
                               "comes from", items=(
        ("EMISSION", "Own Glow", "The volumes glow with the colour ramp's colour (emission and absorption); the "
                                 "scene's lights light isosurfaces only"),
        ("LIT", "Scene Lights", "The scene's lights and the world light the volumes, with the shadows they cast "
                                "(single scattering, noise-free); the ramp's opacity stays, Scatter Color sets "
                                "their colour; volumes with an emission grid keep their glow")))
    scatter_color: FloatVectorProperty(name="Scatter Color", subtype="COLOR", size=3, min=0.0, max=1.0,
                                       default=(0.8, 0.8, 0.8),
                                       description="Share of the light a volume stops that it scatters, per "
                                                   "channel (the Principled Volume's Color)")
    anisotropy: FloatProperty(name="Anisotropy", default=0.0, min=-0.95, max=0.95, subtype="FACTOR",
                              description="Which way the light scatters: 0 evenly, above 0 forward (smoke bright "
                                          "against the light), below 0 back towards the light")
    isosurfaces: CollectionProperty(type=TETVOL_IsosurfaceItem)
    isosurface_index: IntProperty(name="Active Isosurface", default=0)
    look_emission: StringProperty(name="Look's Emission", default="", options={"HIDDEN"},
                                  description="The emission of the render preset applied last (JSON; empty: "
                                              "none), given to volumes that appear after it")

    light_mode: EnumProperty(name="Light", default="HEADLIGHT", description="What lights the isosurfaces",
                             items=(
        ("HEADLIGHT", "Headlight", "A light at the camera"),
        ("SUN", "Sun Lights", "The scene's visible Sun lights (a headlight if there are none)")))
    ambient: FloatProperty(name="Ambient", default=0.2, min=0.0, soft_max=1.0,
                           description="Light an isosurface gets from everywhere, lit or not")
    diffuse: FloatProperty(name="Diffuse", default=0.7, min=0.0, soft_max=1.0,
                           description="Matte light on isosurfaces, brightest where they face the light")
    specular: FloatProperty(name="Specular", default=0.3, min=0.0, soft_max=1.0,
                            description="Strength of the highlights on isosurfaces")
    shininess: FloatProperty(name="Shininess", default=32.0, min=0.0, soft_max=256.0,
                             description="Size of the highlights: higher is smaller and sharper")

    mode: EnumProperty(name="Integration", default="PREINT", description="How light through the volume is summed",
                       items=(
        ("PREINT", "Pre-integrated", "From a precomputed table (fast; differences below what a display shows)"),
        ("EXACT", "Exact", "The closed-form integral of each segment (slower, no table error)")))
    use_early_termination: BoolProperty(name="Early Termination", default=True,
                                        description="Stop a ray once it is nearly opaque")
    early_termination: FloatProperty(name="Threshold", default=0.999, min=0.5, max=1.0, precision=4,
                                     description="Opacity at which a ray stops")
    samples: EnumProperty(name="Samples", default="1", description="Rays per pixel, on a regular grid",
                          items=(("1", "1", "One ray per pixel"), ("4", "4", "2x2 rays per pixel"),
                                 ("9", "9", "3x3 rays per pixel"), ("16", "16", "4x4 rays per pixel")))
    voxel_quality: EnumProperty(
        name="Voxels", default=conversion_logic.DEFAULT_QUALITY,
        description="How faithfully volumes follow their voxels' smooth (trilinear) blend, the one Cycles renders",
        items=(
            ("DRAFT", "Draft", "Fastest: voxels blended linearly inside tetrahedra, slightly off Cycles' blend "
             "(smoke.vdb: 1.5e-3 off, a 512x512 frame in 0.19 s)"),
            ("FINAL", "Final", "The voxels' own smooth blend, as Cycles samples it, to float precision "
             "(smoke.vdb: 1e-7 off, 0.29 s); converts as fast as Draft"),
            ("COARSE", "Coarse", "Fewer, larger tetrahedra where the voxels are nearly linear and the voxels' own "
             "blend elsewhere, within Tolerance of it (smoke.vdb at 0.001: 1.2e-4 off, 0.27 s; converts in "
             "about twice Final's time)")))
    split: EnumProperty(name="Split", default="6", description="Tetrahedra per voxel cell (Draft and Final)", items=(
        ("6", "6", "Six tetrahedra per cell: the smoothest Draft"),
        ("5", "5", "Five tetrahedra per cell: a sixth fewer, for large volumes")))
    conversion_tolerance: FloatProperty(
        name="Tolerance", default=conversion_logic.DEFAULT_TOLERANCE, min=0.0001, max=0.1, soft_max=0.01,
        precision=4, step=0.01, description="Coarse voxels: the largest departure allowed from the voxels' own "
        "blend, as a fraction of the volume's value range; larger is fewer, larger tetrahedra")
    viewport_pixel_size: EnumProperty(
        name="Viewport Pixel Size", default="AUTO",
        description="Size of the pixels the Rendered viewport refines to: larger is faster and coarser", items=(
            ("AUTO", "Automatic", "The interface's pixel size (2 on a high-resolution display)"),
            ("1", "1x", "The viewport's own pixels"), ("2", "2x", "Pixels twice as wide"),
            ("4", "4x", "Pixels four times as wide"), ("8", "8x", "Pixels eight times as wide")))
    backend: EnumProperty(name="Backend", default="CPU", description="Where TetVol renders", items=(
        ("CPU", "CPU", "CPU threads"), ("CUDA", "CUDA", "An NVIDIA GPU")))
    threads: IntProperty(name="Threads", default=0, min=0, max=1024, description="CPU threads (0: all)")


CELL_DATA_ITEMS = (
    ("CELLS", "Per Cell", "Constant in each cell, jumping at faces, as the file holds it"),
    ("POINTS", "On Points", "Averaged to the points (volume-weighted): smooth, and isosurfaces can show it"))


class TETVOL_VolumeSettings(bpy.types.PropertyGroup):
    data_version: IntProperty(name="Data Version", default=0, options={"HIDDEN"},
                              description="The TetVol data version these settings were saved with (0: older)")
    grid: StringProperty(name="Grid", default="",
                         description="Grid to render (empty: density, else the first float grid)")
    emission_grid: StringProperty(name="Emission Grid", default="",
                                  description="Grid that gives light of its own, as fire's flame or temperature "
                                              "(empty: none); the grid above still absorbs")
    emission_mode: EnumProperty(name="Emission", default="BLACKBODY", description="How the emission grid glows",
                                items=(
        ("BLACKBODY", "Blackbody", "As a body at the grid's temperature, as Cycles' Principled Volume"),
        ("COLOR", "Colour", "A colour, brighter with the grid's value"),
        ("RAMP", "Ramp", "A colour ramp over the grid's values, times Strength")))
    emission_tree: PointerProperty(type=bpy.types.NodeTree, name="Emission Ramp Data",
                                   description="Hidden node group owning the emission's colour ramp")
    blackbody_intensity: FloatProperty(name="Blackbody Intensity", default=1.0, min=0.0, max=1.0, subtype="FACTOR",
                                       description="1: as bright as a real body at that temperature; lower fades "
                                                   "towards an even glow")
    temperature_units: EnumProperty(name="Temperature Grid", default="AUTO",
                                    description="What the emission grid's values are", items=(
        ("AUTO", "Automatic", "Kelvin where the grid's largest value exceeds 100 (a grid in kelvin), else a scale "
                              "of Temperature (a normalised grid)"),
        ("SCALED", "Scaled", "The grid times Temperature, as Cycles' Principled Volume (Blender's flame grid runs "
                             "from 0 to 1)"),
        ("KELVIN", "Kelvin", "The grid's values are kelvin; Temperature is not used")))
    temperature: FloatProperty(name="Temperature", default=1000.0, min=0.0, soft_max=10000.0, subtype="TEMPERATURE",
                               description="Kelvin at a grid value of 1 (the grid scales it), for a scaled grid")
    blackbody_tint: FloatVectorProperty(name="Tint", subtype="COLOR", size=3, min=0.0, default=(1.0, 1.0, 1.0),
                                        description="Colour the blackbody light is multiplied by")
    emission_color: FloatVectorProperty(name="Colour", subtype="COLOR", size=3, min=0.0, default=(1.0, 0.45, 0.1),
                                        description="Colour of the light")
    look_applied: StringProperty(name="Look Applied", default="", options={"HIDDEN"},
                                 description="The scene's preset emission this volume was given last (JSON)")
    emission_strength: FloatProperty(name="Strength", default=1.0, min=0.0, soft_max=100.0,
                                     description="Light per Blender unit at a grid value of 1 (Colour), or where "
                                                 "the ramp is white (Ramp)")


class TETVOL_ObjectSettings(bpy.types.PropertyGroup):
    data_version: IntProperty(name="Data Version", default=0, options={"HIDDEN"},
                              description="The TetVol data version these settings were saved with (0: older)")
    mesh_path: StringProperty(name="Mesh File", subtype="FILE_PATH", default="",
                              description="Tetrahedral mesh file this object renders (set by Import)")
    field: StringProperty(name="Field", default="", description="Point field of the mesh to render")
    solution_path: StringProperty(name="PLOT3D Solution", subtype="FILE_PATH", default="",
                                  description="Solution (.q) file of a PLOT3D grid (set by Import)")
    function_path: StringProperty(name="PLOT3D Functions", subtype="FILE_PATH", default="",
                                  description="Function (.f) file of a PLOT3D grid (set by Import)")
    cell_data: EnumProperty(name="Cell Data", default="CELLS", items=CELL_DATA_ITEMS,
                            description="How the file's cell data (one value per cell) is rendered")
    sequence: BoolProperty(name="Sequence", default=False,
                           description="The mesh file is one step of a time series (a .pvd collection or "
                                       "numbered files): the object shows the step of the current frame")
    frame_start: IntProperty(name="Start Frame", default=1,
                             description="Frame at which the series' first step shows")


def _package() -> str:
    """The extension's package (this module is its addon.properties)."""
    return __package__.rpartition(".")[0] or __package__


class TETVOL_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = _package()

    cache_megabytes: IntProperty(
        name="Conversion Cache", default=4096, min=64, soft_max=65536, subtype="NONE",
        description="Memory (MB) for volumes converted to tetrahedra and kept for the next frames; the least "
                    "recently used go first once it is full")

    def draw(self, _context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "cache_megabytes", text="Conversion Cache (MB)")


classes = (TETVOL_IsosurfaceItem, TETVOL_RenderSettings, TETVOL_VolumeSettings, TETVOL_ObjectSettings,
           TETVOL_AddonPreferences)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.tetvol = PointerProperty(type=TETVOL_RenderSettings)
    bpy.types.Volume.tetvol = PointerProperty(type=TETVOL_VolumeSettings)
    bpy.types.Object.tetvol = PointerProperty(type=TETVOL_ObjectSettings)


def unregister():
    del bpy.types.Object.tetvol
    del bpy.types.Volume.tetvol
    del bpy.types.Scene.tetvol
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
