// Skin, shadows and the blend (3.16-3.19): twin of _radiance_impl in jaxfur/shading.py.
// Prepended by the loader: #version, the feature #defines (jaxfur/gl/program.py), then
// safe.glsl, tangents.glsl, hair.glsl, opacity.glsl, wetness.glsl.

struct FurParams {
    float l, rb, rt, D, ni, Kd, Ks, p;
    float rho_reflect, rho_transmit, rho_surface, wmin, wmax, s, Kdskin;
};

uniform FurParams dry;  // the parameters (or the dry set of a WetDry)
#ifdef WET_DRY
uniform FurParams wet;
uniform float fu;
#endif
uniform vec3 light_dir[N_LIGHTS_ARRAY];
uniform vec3 light_color[N_LIGHTS_ARRAY];

uniform sampler2D gb_normal;
uniform sampler2D gb_tangent;
uniform sampler2D gb_view;
uniform sampler2D gb_albedo;
#ifdef SKIN
uniform sampler2D gb_skin;
#endif
#ifdef TANGENT_MAP
uniform sampler2D gb_tangent_map;
#endif
#ifdef LOCAL_WETNESS
uniform sampler2D gb_wetness;  // the wetness map, or with DRYING the drying map
#endif
#if defined(MASK) && !defined(GBUFFER_PACKED)
uniform sampler2D gb_mask;
#endif

out vec4 frag;

// Where each plane lives: separate textures (the default, from a NumPy G-buffer) or the
// packed render targets of the G-buffer pass (GBUFFER_PACKED: mask in normal.a, wetness
// in albedo.a, drying in tangent_map.a).
#ifdef GBUFFER_PACKED
#define MASK_OF(ij) texelFetch(gb_normal, ij, 0).a
#define WETNESS_OF(ij) texelFetch(gb_wetness, ij, 0).a
#else
#define MASK_OF(ij) texelFetch(gb_mask, ij, 0).r
#define WETNESS_OF(ij) texelFetch(gb_wetness, ij, 0).r
#endif
#ifdef INVERT_WETNESS
#define MAP_OF(ij) (1.0 - WETNESS_OF(ij))  // drying without a drying map: the inverted wetness map
#else
#define MAP_OF(ij) WETNESS_OF(ij)
#endif

FurParams at_wetness(float w) {  // (3.20)
    FurParams P = dry;
#ifdef WET_DRY
    P.l = dry.l + w * (wet.l - dry.l);
    P.rb = dry.rb + w * (wet.rb - dry.rb);
    P.Kd = dry.Kd + w * (wet.Kd - dry.Kd);
    P.Ks = dry.Ks + w * (wet.Ks - dry.Ks);
    P.p = dry.p + w * (wet.p - dry.p);
#endif
    return P;
}

void main() {
    ivec2 ij = ivec2(gl_FragCoord.xy);
#ifdef MASK
    if (MASK_OF(ij) < 0.5) { frag = vec4(0.0); return; }
#endif
    vec3 N, T, E;
#ifdef TANGENT_MAP
    vec3 tm = texelFetch(gb_tangent_map, ij, 0).rgb;
    bool use_map = true;
#else
    vec3 tm = vec3(0.0);
    bool use_map = false;
#endif
    hair_frame(texelFetch(gb_normal, ij, 0).rgb, texelFetch(gb_tangent, ij, 0).rgb,
               texelFetch(gb_view, ij, 0).rgb, tm, use_map, N, T, E);
#ifdef WET_DRY
#ifdef LOCAL_WETNESS
    FurParams P = at_wetness(local_wetness(fu, MAP_OF(ij)));
#else
    FurParams P = at_wetness(fu);
#endif
#else
    FurParams P = dry;
#endif
    vec3 albedo = texelFetch(gb_albedo, ij, 0).rgb;
#ifdef SKIN
    vec3 psi_skin = P.Kdskin * texelFetch(gb_skin, ij, 0).rgb;  // (3.16)
#else
    vec3 psi_skin = P.Kdskin * albedo;
#endif
    vec3 cTE;
    float sin_TE = sin_between(T, E, cTE);
    float cos_TE = dot(T, E);
    float DA = P.D * A_h(P.l, P.rb, P.rt);
    float aE = alpha_f(sin_TE, dot(E, N), DA, P.ni);  // alpha_f(E)
    vec3 radiance = vec3(0.0);
    for (int i = 0; i < N_LIGHTS; ++i) {
        vec3 L = normalize_or(light_dir[i], vec3(0.0, 0.0, 1.0), EPS);
        vec3 cTL;
        float sin_TL = sin_between(T, L, cTL);
        float NL = dot(N, L);
        float aL = alpha_f(sin_TL, NL, DA, P.ni);  // alpha_f(L_i)
#ifdef HAIR_SHADOW
        float w_hair = aE * (1.0 - P.s * aL);  // (3.18)
#else
        float w_hair = aE;
#endif
#ifdef DIRECTIONAL
        w_hair *= f_dir(K_dihedral(cTL, cTE, sin_TL, sin_TE), P.rho_reflect, P.rho_transmit);
#else
        w_hair *= P.rho_reflect;
#endif
#ifdef SURFACE_SHADOW
        w_hair *= f_surface(NL, P.rho_surface, P.wmin, P.wmax);
#endif
        float w_skin = (1.0 - aE) * (1.0 - aL);  // (3.17)
        vec3 hair = w_hair * psi_diffuse(P.Kd, sin_TL) * albedo;
#ifdef SPECULAR
        float one_minus_base;
        float base = specular_base(dot(T, L), cos_TE, sin_TL, sin_TE, one_minus_base);
        hair += w_hair * psi_specular(P.Ks, P.p, base, one_minus_base);
#endif
        radiance += light_color[i] * (hair + w_skin * psi_skin);  // (3.19)
    }
    frag = vec4(radiance, 1.0);
}
