// SSAA resolve: the box filter of each pixel's SSAA x SSAA samples (render.downsample's
// twin); with ENCODE_SRGB also the sRGB encoding for display (the twin of
// jaxfur/model/_colour.py's srgb_encode, with its SRGB_* constants as generated #defines).
uniform sampler2D samples;
out vec4 frag;

vec3 srgb_encode(vec3 x) {
    x = clamp(x, 0.0, 1.0);
    vec3 lo = SRGB_SLOPE * x;
    vec3 hi = SRGB_SCALE * pow(max(x, vec3(SRGB_LINEAR_KNEE)), vec3(1.0 / SRGB_GAMMA)) - SRGB_OFFSET;
    return mix(hi, lo, lessThanEqual(x, vec3(SRGB_LINEAR_KNEE)));
}

void main() {
    ivec2 base = ivec2(gl_FragCoord.xy) * SSAA;
    vec3 sum = vec3(0.0);
    for (int dy = 0; dy < SSAA; ++dy)
        for (int dx = 0; dx < SSAA; ++dx)
            sum += texelFetch(samples, base + ivec2(dx, dy), 0).rgb;
    vec3 c = sum / float(SSAA * SSAA);
#ifdef ENCODE_SRGB
    c = srgb_encode(c);
#endif
    frag = vec4(c, 1.0);
}
