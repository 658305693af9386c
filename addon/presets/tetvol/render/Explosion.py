import bpy
settings = bpy.context.scene.tetvol
settings.range_mode = 'AUTO'
settings.range_low = 0.0
settings.range_high = 1.0
settings.density = 1.2
settings.light_mode = 'HEADLIGHT'
settings.ambient = 0.25
settings.diffuse = 0.7
settings.specular = 0.3
settings.shininess = 32.0
settings.volume_light = 'EMISSION'
settings.scatter_color = (0.8, 0.8, 0.8)
settings.anisotropy = 0.0
bpy.ops.tetvol.preset_apply_data(data='{"emission": {"color": [1.0, 0.45, 0.1], "grids": ["flame", "temperature", "heat"], "intensity": 1.0, "mode": "BLACKBODY", "strength": 1.0, "temperature": 4000.0, "tint": [1.0, 0.9, 0.8], "units": "AUTO"}, "isosurfaces": [], "transfer_function": {"color_mode": "RGB", "elements": [[0.0, [0.002, 0.002, 0.002, 1.0]], [1.0, [0.008, 0.0072, 0.0064, 1.0]]], "hue_interpolation": "NEAR", "interpolation": "LINEAR", "opacity": [[0.0, 0.0, "AUTO"], [0.15, 0.2, "AUTO"], [1.0, 1.0, "AUTO"]]}}')
