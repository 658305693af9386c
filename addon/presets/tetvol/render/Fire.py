import bpy
settings = bpy.context.scene.tetvol
settings.range_mode = 'AUTO'
settings.range_low = 0.0
settings.range_high = 1.0
settings.extinction_scale = 1.2
settings.light_mode = 'HEADLIGHT'
settings.ambient = 0.25
settings.diffuse = 0.7
settings.specular = 0.3
settings.shininess = 32.0
bpy.ops.tetvol.preset_apply_data(data='{"isosurfaces": [], "transfer_function": {"color_mode": "RGB", "elements": [[0.0, [0.05, 0.0, 0.0, 1.0]], [0.25, [0.8, 0.08, 0.0, 1.0]], [0.55, [1.0, 0.45, 0.02, 1.0]], [0.85, [1.0, 0.85, 0.3, 1.0]], [1.0, [1.0, 1.0, 0.85, 1.0]]], "hue_interpolation": "NEAR", "interpolation": "LINEAR", "opacity": [[0.0, 0.0, "AUTO"], [0.2, 0.08, "AUTO"], [0.6, 0.45, "AUTO"], [1.0, 1.0, "AUTO"]]}}')
