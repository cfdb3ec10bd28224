// SSAA resolve: the box filter of each pixel's SSAA x SSAA samples (render.downsample's
// twin); with ENCODE_SRGB also the sRGB encoding for display (colour.srgb_encode's twin).
uniform sampler2D samples;
out vec4 frag;

vec3 srgb_encode(vec3 x) {
    x = clamp(x, 0.0, 1.0);
    return mix(12.92 * x, 1.055 * pow(max(x, vec3(0.0031308)), vec3(1.0 / 2.4)) - 0.055, step(vec3(0.0031308), x));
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
