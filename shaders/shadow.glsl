// Cast shadows from the shadow maps: twin of jaxfur/model/_cast_shadow.py (docs/model.md).
// Prepended by the loader (jaxfur/gl/_program.py) where CAST_SHADOWS is defined, after
// #version, the generated constants (SHADOW_*) and N_SHADOWS.
uniform sampler2D shadow_atlas;  // window depth from each light, SHADOW_MAP_SIZE^2 slots
uniform mat4 light_view_proj[N_SHADOWS];  // orthographic, of the mesh's bounding sphere
uniform vec3 shadow_light[N_SHADOWS];  // unit directions toward the lights
uniform float shadow_offset;  // the normal offset, a world length

// 1 where the depth stored at texel (x, y) of light slot is not in front of ref (less the
// bias), else 0; outside the slot 1 (nothing there casts).
float shadow_texel(int x, int y, int slot, float ref) {
    if (x < 0 || y < 0 || x >= SHADOW_MAP_SIZE || y >= SHADOW_MAP_SIZE) return 1.0;
    float d = texelFetch(shadow_atlas, ivec2(x + slot * SHADOW_MAP_SIZE, y), 0).r;
    return ref <= d + SHADOW_DEPTH_BIAS ? 1.0 : 0.0;
}

// The bilinear percentage-closer filter at texel coordinates st (centres at k + 1/2).
float shadow_filter(vec2 st, int slot, float ref) {
    vec2 g = st - 0.5;
    vec2 b = floor(g);
    vec2 f = g - b;
    int x = int(b.x), y = int(b.y);
    float bottom = mix(shadow_texel(x, y, slot, ref), shadow_texel(x + 1, y, slot, ref), f.x);
    float top = mix(shadow_texel(x, y + 1, slot, ref), shadow_texel(x + 1, y + 1, slot, ref), f.x);
    return mix(bottom, top, f.y);
}

// The visibility of light i at the surface point P with unit normal N: 3 x 3 filters one
// texel apart, counted in full where N.L >= SHADOW_FACING, not at all where N.L <= 0.
float cast_shadow(vec3 P, vec3 N, int i) {
    float facing = clamp(dot(N, shadow_light[i]) / SHADOW_FACING, 0.0, 1.0);
    if (!(facing > 0.0)) return 1.0;  // turned away: the surface shadow's (3.6)
    vec3 c = (light_view_proj[i] * vec4(P + shadow_offset * N, 1.0)).xyz;  // w = 1
    vec2 st = (c.xy * 0.5 + 0.5) * float(SHADOW_MAP_SIZE);
    float ref = c.z * 0.5 + 0.5;
    float lit = 0.0;
    for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) lit += shadow_filter(st + vec2(dx, dy), i, ref);
    }
    return 1.0 - facing * (1.0 - lit / 9.0);
}
