// Hair tangents (SPEC 4): twin of jaxfur/model/_tangents.py. TANGENT_MAP_MIN_LENGTH and
// COMB_MIN_LENGTH are generated #defines (jaxfur/gl/_program.py).

// T = normalize(2 rgb - 1), R = X, G = Y, B = Z; near-zero texels fall back.
vec3 decode_tangent_map(vec3 rgb, vec3 fallback) {
    return normalize_or(2.0 * rgb - 1.0, fallback, TANGENT_MAP_MIN_LENGTH);
}

// The combing direction on the tangent plane, lifted along N; c parallel to N gives N.
vec3 comb_tangent(vec3 N, vec3 c, float lift) {
    vec3 t = normalize_or(c - dot(c, N) * N, N, COMB_MIN_LENGTH);
    return normalize_or(t + lift * N, N, EPS);
}

// Unit N, T, E with the same fallbacks as hair_frame in _tangents.py; the tangent map is
// decoded where the program has one (TANGENT_MAP). With UNIT_FRAME (the forward pass, and
// the shading of the G-buffer pass's own targets) normal, tangent and view are already
// normalize_or's results (forward.frag, gbuffer.frag: unit, or a unit fallback), so they
// are not normalised a second time (a rounding apart, the same vectors).
void hair_frame(vec3 normal, vec3 tangent, vec3 view, vec3 tangent_map, out vec3 N, out vec3 T,
                out vec3 E) {
#ifdef UNIT_FRAME
    N = normal;
    E = view;
    T = tangent;
#ifdef TANGENT_MAP
    T = decode_tangent_map(tangent_map, T);
#endif
#else
    N = normalize_or(normal, vec3(0.0, 0.0, 1.0), EPS);
    E = normalize_or(view, N, EPS);
    T = tangent;
#ifdef TANGENT_MAP
    T = decode_tangent_map(tangent_map, T);
#endif
    T = normalize_or(T, N, EPS);
#endif
}

// The tangent the specular lobe sees: T tilted toward N (docs/model.md R30); T where the sum
// vanishes. Twin of specular_tangent in _tangents.py.
vec3 specular_tangent(vec3 T, vec3 N, float shift) {
    return normalize_or(T + shift * N, T, EPS);
}
