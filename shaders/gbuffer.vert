// G-buffer pass: world-space attributes to the fragment shader.
uniform mat4 view_proj;
in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;
in vec3 in_comb;
in vec2 in_maps;  // per-vertex wetness and drying map values (VERTEX_WETNESS, VERTEX_DRYING)
out vec3 v_position;
out vec3 v_normal;
out vec2 v_uv;
out vec3 v_comb;
out vec2 v_maps;
// the same depths in every program built from this stage (the forward depth pre-pass)
invariant gl_Position;
void main() {
    v_position = in_position;
    v_normal = in_normal;
    v_uv = in_uv;
    v_comb = in_comb;
    v_maps = in_maps;
    gl_Position = view_proj * vec4(in_position, 1.0);
}
