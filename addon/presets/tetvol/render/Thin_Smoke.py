import bpy
settings = bpy.context.scene.tetvol
settings.range_mode = 'AUTO'
settings.range_low = 0.0
settings.range_high = 1.0
settings.density = 0.35
settings.light_mode = 'HEADLIGHT'
settings.ambient = 0.25
settings.diffuse = 0.7
settings.specular = 0.3
settings.shininess = 32.0
settings.volume_light = 'EMISSION'
settings.scatter_color = (0.8, 0.8, 0.8)
settings.anisotropy = 0.0
bpy.ops.tetvol.preset_apply_data(data='{"isosurfaces": [], "transfer_function": {"color_mode": "RGB", "elements": [[0.0, [0.55, 0.6, 0.7, 1.0]], [1.0, [0.95, 0.95, 1.0, 1.0]]], "hue_interpolation": "NEAR", "interpolation": "LINEAR", "opacity": [[0.0, 0.0, "AUTO"], [0.5, 0.35, "AUTO"], [1.0, 1.0, "AUTO"]]}}')
