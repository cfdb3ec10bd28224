// G-buffer pass: the planes of jaxfur.GBuffer, one render target each (alpha of the first
// marks coverage; the tangent map + drying target, the skin target and the cast shadows'
// visibility target only when the scene has them). Prepended by the loader
// (jaxfur/gl/_program.py): #version, the generated constants and map #defines (HAS_*,
// TWO_SIDED, CAST_SHADOWS), safe.glsl, tangents.glsl and, with CAST_SHADOWS, shadow.glsl.
uniform vec3 eye;
uniform float lift;
uniform sampler2D albedo_map;
#ifdef HAS_SKIN
uniform sampler2D skin_map;
#endif
#ifdef HAS_WETNESS
uniform sampler2D wetness_map;
#endif
#ifdef HAS_TANGENT_MAP
uniform sampler2D tangent_map;
#endif
#ifdef HAS_DRYING
uniform sampler2D drying_map;
#endif
in vec3 v_position;
in vec3 v_normal;
in vec2 v_uv;
in vec3 v_comb;
in vec2 v_maps;  // per-vertex map values, interpolated (mesh files without UVs too)
layout(location = 0) out vec4 out_normal;
layout(location = 1) out vec4 out_tangent;
layout(location = 2) out vec4 out_view;
layout(location = 3) out vec4 out_albedo_wetness;
#if defined(HAS_TANGENT_MAP) || defined(HAS_DRYING)
layout(location = 4) out vec4 out_tangent_map_drying;  // only when the scene has these maps
#ifdef HAS_SKIN
layout(location = 5) out vec4 out_skin;  // the skin colour, when the scene has its own
#endif
#elif defined(HAS_SKIN)
layout(location = 4) out vec4 out_skin;
#endif
#ifdef CAST_SHADOWS  // the last target: one light a channel (N_SHADOWS <= 4, shadow.glsl)
layout(location = VISIBILITY_LOCATION) out vec4 out_visibility;
#endif

void main() {
    vec3 N = normalize_or(v_normal, vec3(0.0, 0.0, 1.0), EPS);
    vec3 E = normalize_or(eye - v_position, N, EPS);
#ifdef TWO_SIDED
    if (dot(N, E) < 0.0) N = -N;  // an open mesh: the side of the surface the camera sees
#endif
    // one-sided (closed meshes, SPEC 4): N stays the mesh's; E.N <= 0 gives alpha_f(E) = 1
    out_normal = vec4(N, 1.0);
    out_tangent = vec4(comb_tangent(N, v_comb, lift), 0.0);
    out_view = vec4(E, 0.0);
    float w = 0.0;
#if defined(VERTEX_WETNESS)
    w = v_maps.x;
#elif defined(HAS_WETNESS)
    w = texture(wetness_map, v_uv).r;
#endif
    out_albedo_wetness = vec4(texture(albedo_map, v_uv).rgb, w);
#ifdef HAS_SKIN
    out_skin = vec4(texture(skin_map, v_uv).rgb, 0.0);
#endif
#if defined(HAS_TANGENT_MAP) || defined(HAS_DRYING)
    vec3 tm = vec3(0.5);
    float d = 0.0;
#ifdef HAS_TANGENT_MAP
    tm = texture(tangent_map, v_uv).rgb;
#endif
#if defined(VERTEX_DRYING)
    d = v_maps.y;
#elif defined(HAS_DRYING)
    d = texture(drying_map, v_uv).r;
#endif
    out_tangent_map_drying = vec4(tm, d);
#endif
#ifdef CAST_SHADOWS
    vec4 vis = vec4(1.0);
    for (int i = 0; i < N_SHADOWS; ++i) vis[i] = cast_shadow(v_position, N, i);
    out_visibility = vis;
#endif
}
