// SPDX-License-Identifier: GPL-3.0-or-later
//
// Two-sided Blinn–Phong shading of isosurface hits. The normal is turned
// towards the viewer, so both sides of a surface light the same way. With no
// directional lights the light is a headlight: it sits at the eye, so the
// light and half vectors both equal the direction back along the ray.
#pragma once

#include <cstdint>

#include "../common/vec.h"

namespace tetvol {

constexpr int kMaxLights = 8;

struct DirectionalLight {
    Vec3f to_light;  // unit vector from the surface towards the light
    Vec3f color;     // already multiplied by the intensity
};

struct ShadingParams {
    float ambient = 0.2f;
    float diffuse = 0.7f;
    float specular = 0.3f;
    float shininess = 32.0f;
    int32_t num_lights = 0;  // 0: headlight
    DirectionalLight lights[kMaxLights];
};

TETVOL_HD inline float pow_positive(float x, float e) { return x > 0.0f ? powf(x, e) : 0.0f; }

// color: surface colour; n: unit normal; view: unit vector from the surface to the eye.
TETVOL_HD inline Vec3f shade_blinn_phong(const ShadingParams& s, Vec3f color, Vec3f n, Vec3f view) {
    if (dot(n, view) < 0.0f) n = n * -1.0f;
    Vec3f diffuse{0, 0, 0}, specular{0, 0, 0};
    if (s.num_lights == 0) {
        const float nl = dot(n, view);  // headlight: light = half vector = view
        diffuse = Vec3f{nl, nl, nl};
        const float sp = pow_positive(nl, s.shininess);
        specular = Vec3f{sp, sp, sp};
    } else {
        for (int i = 0; i < s.num_lights; ++i) {
            const DirectionalLight& light = s.lights[i];
            const float nl = dot(n, light.to_light);
            if (nl <= 0.0f) continue;
            diffuse = diffuse + light.color * nl;
            Vec3f h = light.to_light + view;
            const float hl = length(h);
            if (hl > 0.0f) h = h * (1.0f / hl);
            specular = specular + light.color * pow_positive(dot(n, h), s.shininess);
        }
    }
    return Vec3f{color.x * (s.ambient + s.diffuse * diffuse.x) + s.specular * specular.x,
                 color.y * (s.ambient + s.diffuse * diffuse.y) + s.specular * specular.y,
                 color.z * (s.ambient + s.diffuse * diffuse.z) + s.specular * specular.z};
}

}  // namespace tetvol
