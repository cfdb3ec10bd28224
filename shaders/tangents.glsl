// Hair tangents (SPEC 4): twin of jaxfur/tangents.py.

const float TANGENT_MAP_MIN_LENGTH = 0.02;

// T = normalize(2 rgb - 1), R = X, G = Y, B = Z; near-zero texels fall back.
vec3 decode_tangent_map(vec3 rgb, vec3 fallback) {
    return normalize_or(2.0 * rgb - 1.0, fallback, TANGENT_MAP_MIN_LENGTH);
}

// Unit N, T, E with the same fallbacks as hair_frame in tangents.py.
void hair_frame(vec3 normal, vec3 tangent, vec3 view, vec3 tangent_map_rgb, bool use_map,
                out vec3 N, out vec3 T, out vec3 E) {
    N = normalize_or(normal, vec3(0.0, 0.0, 1.0), EPS);
    E = normalize_or(view, N, EPS);
    T = use_map ? decode_tangent_map(tangent_map_rgb, tangent) : tangent;
    T = normalize_or(T, N, EPS);
}
