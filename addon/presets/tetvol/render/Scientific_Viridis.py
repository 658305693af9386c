import bpy
settings = bpy.context.scene.tetvol
settings.range_mode = 'AUTO'
settings.range_low = 0.0
settings.range_high = 1.0
settings.density = 0.8
settings.light_mode = 'HEADLIGHT'
settings.ambient = 0.25
settings.diffuse = 0.7
settings.specular = 0.3
settings.shininess = 32.0
settings.volume_light = 'EMISSION'
settings.scatter_color = (0.8, 0.8, 0.8)
settings.anisotropy = 0.0
bpy.ops.tetvol.preset_apply_data(data='{"isosurfaces": [], "transfer_function": {"color_mode": "RGB", "elements": [[0.0, [0.267, 0.005, 0.329, 1.0]], [0.25, [0.229, 0.322, 0.546, 1.0]], [0.5, [0.128, 0.567, 0.551, 1.0]], [0.75, [0.369, 0.789, 0.383, 1.0]], [1.0, [0.993, 0.906, 0.144, 1.0]]], "hue_interpolation": "NEAR", "interpolation": "LINEAR", "opacity": [[0.0, 0.0, "AUTO"], [1.0, 1.0, "AUTO"]]}}')
