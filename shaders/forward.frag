// The forward pass: the surface quantities the G-buffer pass would write (gbuffer.frag),
// as expressions of the interpolated vertex attributes, for shading.frag to read in place
// of its G-buffer planes. Prepended by the loader (jaxfur/gl/_program.py) after
// #version, the generated constants, the feature #defines, FORWARD, the map #defines of
// the G-buffer pass (HAS_*, VERTEX_*, TWO_SIDED) and the equation files; shading.frag
// follows. Each expression is gbuffer.frag's, so the two GL paths shade the same values.
uniform vec3 eye;
uniform float lift;
uniform sampler2D albedo_tex;
#ifdef HAS_SKIN
uniform sampler2D skin_tex;
#endif
#ifdef HAS_WETNESS
uniform sampler2D wetness_tex;
#endif
#ifdef HAS_TANGENT_MAP
uniform sampler2D tangent_tex;
#endif
#ifdef HAS_DRYING
uniform sampler2D drying_tex;
#endif
in vec3 v_position;
in vec3 v_normal;
in vec2 v_uv;
in vec3 v_comb;
in vec2 v_maps;  // per-vertex map values, interpolated

#define SURFACE_N normalize_or(v_normal, vec3(0.0, 0.0, 1.0), EPS)
#define VIEW_OF(ij) normalize_or(eye - v_position, SURFACE_N, EPS)
#ifdef TWO_SIDED  // an open mesh: the side of the surface the camera sees
#define NORMAL_OF(ij) (dot(SURFACE_N, VIEW_OF(ij)) < 0.0 ? -SURFACE_N : SURFACE_N)
#else  // one-sided (closed meshes, SPEC 4)
#define NORMAL_OF(ij) SURFACE_N
#endif
#define TANGENT_OF(ij) comb_tangent(NORMAL_OF(ij), v_comb, lift)
#define ALBEDO_OF(ij) texture(albedo_tex, v_uv).rgb
#define SKIN_OF(ij) texture(skin_tex, v_uv).rgb  // read only with SKIN (HAS_SKIN)
#define MASK_OF(ij) 1.0  // every fragment of the mesh is covered
#if defined(VERTEX_WETNESS)
#define WETNESS_OF(ij) v_maps.x
#elif defined(HAS_WETNESS)
#define WETNESS_OF(ij) texture(wetness_tex, v_uv).r
#else
#define WETNESS_OF(ij) 0.0
#endif
#if defined(VERTEX_DRYING)
#define DRYING_OF(ij) v_maps.y
#elif defined(HAS_DRYING)
#define DRYING_OF(ij) texture(drying_tex, v_uv).r
#else
#define DRYING_OF(ij) 0.0
#endif
#ifdef CAST_SHADOWS  // the shadow maps looked up here, as the G-buffer pass does
#define VISIBILITY_OF(ij, i) cast_shadow(v_position, NORMAL_OF(ij), i)
#endif
#ifdef HAS_TANGENT_MAP
#define TANGENT_MAP_OF(ij) texture(tangent_tex, v_uv).rgb
#else
#define TANGENT_MAP_OF(ij) vec3(0.5)
#endif
