// Cast shadows from the shadow maps: twin of jaxfur/model/_cast_shadow.py (docs/model.md).
// Prepended by the loader (jaxfur/gl/_program.py) where CAST_SHADOWS is defined, after
// #version, the generated constants (SHADOW_*) and N_SHADOWS.
uniform sampler2D shadow_atlas;  // window depth from each light, SHADOW_MAP_SIZE^2 slots
uniform mat4 light_view_proj[N_SHADOWS];  // orthographic, of the mesh's bounding sphere
uniform vec3 shadow_light[N_SHADOWS];  // unit directions toward the lights
uniform float shadow_offset;  // the normal offset, a world length

// 1 where the depth stored at texel (x, y) of light slot is not in front of ref (less the
// bias), else 0. Coordinates are clamped to the slot: the mesh's bounding sphere fills it
// with a margin (SHADOW_MARGIN) wider than the filter's reach, so no surface point's
// texels leave it.
float shadow_texel(int x, int y, int slot, float ref) {
    ivec2 ij = clamp(ivec2(x, y), ivec2(0), ivec2(SHADOW_MAP_SIZE - 1));
    float d = texelFetch(shadow_atlas, ivec2(ij.x + slot * SHADOW_MAP_SIZE, ij.y), 0).r;
    return ref <= d + SHADOW_DEPTH_BIAS ? 1.0 : 0.0;
}

// The percentage-closer filter at texel coordinates st (centres at k + 1/2): the mean of
// 3 x 3 bilinear depth tests one texel apart, which is a separable filter of the 4 x 4
// texels around st with weights (1 - f, 1, 1, f) / 3 along each axis (each texel tested
// once: 16 fetches, not 36).
float shadow_filter(vec2 st, int slot, float ref) {
    vec2 g = st - 0.5;
    vec2 b = floor(g);
    vec2 f = g - b;
    int x = int(b.x) - 1, y = int(b.y) - 1;
    float wx[4] = float[4](1.0 - f.x, 1.0, 1.0, f.x);
    float wy[4] = float[4](1.0 - f.y, 1.0, 1.0, f.y);
    float lit = 0.0;
    for (int j = 0; j < 4; ++j) {
        float row = 0.0;
        for (int k = 0; k < 4; ++k) row += wx[k] * shadow_texel(x + k, y + j, slot, ref);
        lit += wy[j] * row;
    }
    return lit / 9.0;
}

// The visibility of light i at the surface point P with unit normal N: the filter's lit
// share, counted in full where N.L >= SHADOW_FACING, not at all where N.L <= 0.
float cast_shadow(vec3 P, vec3 N, int i) {
    float facing = clamp(dot(N, shadow_light[i]) / SHADOW_FACING, 0.0, 1.0);
    if (!(facing > 0.0)) return 1.0;  // turned away: the surface shadow's (3.6)
    vec3 c = (light_view_proj[i] * vec4(P + shadow_offset * N, 1.0)).xyz;  // w = 1
    vec2 st = (c.xy * 0.5 + 0.5) * float(SHADOW_MAP_SIZE);
    float ref = c.z * 0.5 + 0.5;
    return 1.0 - facing * (1.0 - shadow_filter(st, i, ref));
}
