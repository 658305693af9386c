# SPDX-License-Identifier: GPL-3.0-or-later
"""Panels of the TetVol engine: in the Render properties, and the same transfer function and the grid
choice in the Volume data properties. ``draw()`` only reads data: the node group owning the ramp
and curve is created by an operator button (ID data cannot be written while drawing)."""
import bpy

from . import frame, native, tf_nodes
from .presets import TETVOL_PT_presets


class _TetVolPanel:
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    COMPAT_ENGINES = {"TETVOL"}

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES


class _RenderPanel(_TetVolPanel):
    bl_context = "render"


class _VolumePanel(_TetVolPanel):
    bl_context = "data"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and getattr(context, "volume", None) is not None


def draw_transfer_function(layout, settings):
    pair = tf_nodes.nodes(settings)
    if pair is None:
        layout.operator("tetvol.tf_init", icon="ADD")
        return
    ramp, curve = pair
    if settings.tf_tree.users > 1:
        row = layout.row()
        row.label(text=f"Shared by {settings.tf_tree.users} users", icon="INFO")
        row.operator("tetvol.tf_single_user")
    layout.label(text="Colour")
    layout.template_color_ramp(ramp, "color_ramp", expand=True)
    layout.label(text="Opacity")
    layout.template_curve_mapping(curve, "mapping")
    layout.prop(settings, "density")
    layout.prop(settings, "range_mode")
    row = layout.row(align=True)
    row.enabled = settings.range_mode == "MANUAL"
    row.prop(settings, "range_low")
    row.prop(settings, "range_high")
    layout.operator("tetvol.range_from_data", icon="FILE_REFRESH")


class TETVOL_PT_render(_RenderPanel, bpy.types.Panel):
    bl_label = "TetVol"

    def draw_header_preset(self, context):
        TETVOL_PT_presets.draw_panel_header(self.layout)

    def draw(self, context):
        layout = self.layout
        settings = context.scene.tetvol
        ok, message = native.status()
        layout.label(text=message, icon="CHECKMARK" if ok else "ERROR")
        row = layout.row(align=True)
        row.prop_enum(settings, "backend", "CPU")
        cuda = row.row(align=True)
        cuda_ok, reason = native.cuda_status()
        cuda.enabled = cuda_ok
        cuda.prop_enum(settings, "backend", "CUDA")
        if not cuda_ok:
            layout.label(text=f"CUDA: {reason}", icon="INFO")
        layout.prop(settings, "threads")
        row = layout.row(align=True)
        row.operator("tetvol.convert", icon="MESH_ICOSPHERE")
        row.operator("tetvol.render_image", icon="RENDER_STILL")
        stats = frame.LAST_STATS.get(context.scene.name)
        if stats:
            for part in stats.split("; "):
                layout.label(text=part)


class TETVOL_PT_transfer_function(_RenderPanel, bpy.types.Panel):
    bl_label = "Transfer Function"
    bl_parent_id = "TETVOL_PT_render"

    def draw(self, context):
        draw_transfer_function(self.layout, context.scene.tetvol)


class TETVOL_PT_volume_light(_RenderPanel, bpy.types.Panel):
    bl_label = "Volume Light"
    bl_parent_id = "TETVOL_PT_render"

    def draw(self, context):
        settings = context.scene.tetvol
        layout = self.layout
        layout.prop(settings, "volume_light", expand=True)
        column = layout.column()
        column.active = settings.volume_light == "LIT"
        column.prop(settings, "scatter_color")
        column.prop(settings, "anisotropy")


class TETVOL_UL_isosurfaces(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.prop(item, "enabled", text="")
        row.prop(item, "value", text="", emboss=False)
        row.prop(item, "color", text="")
        row.prop(item, "opacity", text="")


class TETVOL_PT_isosurfaces(_RenderPanel, bpy.types.Panel):
    bl_label = "Isosurfaces"
    bl_parent_id = "TETVOL_PT_render"

    def draw(self, context):
        settings = context.scene.tetvol
        row = self.layout.row()
        row.template_list("TETVOL_UL_isosurfaces", "", settings, "isosurfaces", settings, "isosurface_index", rows=3)
        column = row.column(align=True)
        column.operator("tetvol.isosurface_add", icon="ADD", text="")
        column.operator("tetvol.isosurface_remove", icon="REMOVE", text="")
        if 0 <= settings.isosurface_index < len(settings.isosurfaces):
            item = settings.isosurfaces[settings.isosurface_index]
            column = self.layout.column()
            column.prop(item, "value")
            column.prop(item, "color")
            column.prop(item, "opacity")


class TETVOL_PT_shading(_RenderPanel, bpy.types.Panel):
    bl_label = "Shading"
    bl_parent_id = "TETVOL_PT_render"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        settings = context.scene.tetvol
        column = self.layout.column()
        column.prop(settings, "light_mode")
        for name in ("ambient", "diffuse", "specular", "shininess"):
            column.prop(settings, name)


class TETVOL_PT_quality(_RenderPanel, bpy.types.Panel):
    bl_label = "Quality"
    bl_parent_id = "TETVOL_PT_render"

    def draw(self, context):
        settings = context.scene.tetvol
        column = self.layout.column()
        column.prop(settings, "mode")
        row = column.row(heading="Early Termination")
        row.prop(settings, "use_early_termination", text="")
        sub = row.row()
        sub.enabled = settings.use_early_termination
        sub.prop(settings, "early_termination", text="")
        column.prop(settings, "samples")
        column.prop(settings, "voxel_quality")
        row = column.row()
        row.active = settings.voxel_quality == "COARSE"
        row.prop(settings, "conversion_tolerance")
        row = column.row()
        row.active = settings.voxel_quality != "COARSE"  # an adaptive mesh refines the 6-split's hierarchy
        row.prop(settings, "split")
        column.prop(settings, "viewport_pixel_size")


class TETVOL_PT_film(_RenderPanel, bpy.types.Panel):
    bl_label = "Film"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(context.scene.render, "film_transparent", text="Transparent")
        if not context.scene.render.film_transparent:
            layout.label(text="The world's colour is behind the volumes (World tab)", icon="WORLD")


class TETVOL_PT_world(_TetVolPanel, bpy.types.Panel):
    bl_label = "Background"
    bl_context = "world"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and getattr(context, "world", None) is not None

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        world = context.world
        _, note = frame.world_background(world)
        node = frame.background_node(world)
        if node is not None and note is None:
            layout.prop(node.inputs["Color"], "default_value", text="Color")
            layout.prop(node.inputs["Strength"], "default_value", text="Strength")
        else:
            layout.prop(world, "color")
            if note:
                layout.label(text="Nodes TetVol cannot evaluate feed the Background:", icon="INFO")
                layout.label(text="the Color above is used instead")
        if context.scene.render.film_transparent:
            layout.label(text="Film > Transparent is on: no background is rendered", icon="INFO")


class TETVOL_PT_passes(_TetVolPanel, bpy.types.Panel):
    bl_label = "Passes"
    bl_context = "view_layer"

    def draw(self, context):
        column = self.layout.column(heading="Include")
        column.prop(context.view_layer, "use_pass_z", text="Depth")


class TETVOL_PT_volume(_VolumePanel, bpy.types.Panel):
    bl_label = "TetVol"

    def draw(self, context):
        layout = self.layout
        volume = context.volume
        settings = volume.tetvol
        layout.prop_search(settings, "grid", volume, "grids", text="Grid")
        layout.label(text="Empty: density, else the first float grid")
        layout.prop_search(settings, "emission_grid", volume, "grids", text="Emission Grid")
        if settings.emission_grid:
            layout.prop(settings, "emission_mode")
            if settings.emission_mode == "RAMP":
                node = tf_nodes.emission_ramp(settings)
                if node is None:
                    layout.operator("tetvol.emission_ramp_init", icon="ADD")
                else:
                    layout.template_color_ramp(node, "color_ramp", expand=True)
            names = {"BLACKBODY": ("blackbody_intensity", "temperature_units", "temperature", "blackbody_tint"),
                     "COLOR": ("emission_color", "emission_strength"), "RAMP": ("emission_strength",)}
            for name in names[settings.emission_mode]:
                layout.prop(settings, name)


class TETVOL_PT_volume_transfer_function(_VolumePanel, bpy.types.Panel):
    bl_label = "Transfer Function"
    bl_parent_id = "TETVOL_PT_volume"

    def draw(self, context):
        draw_transfer_function(self.layout, context.scene.tetvol)


classes = (TETVOL_PT_render, TETVOL_PT_transfer_function, TETVOL_PT_volume_light, TETVOL_UL_isosurfaces,
           TETVOL_PT_isosurfaces,
           TETVOL_PT_shading, TETVOL_PT_quality, TETVOL_PT_film, TETVOL_PT_world, TETVOL_PT_passes, TETVOL_PT_volume, TETVOL_PT_volume_transfer_function)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
