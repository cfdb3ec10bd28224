// Skin, shadows and the blend (3.16-3.19): twin of _radiance_impl in jaxfur/model/_shading.py.
// Prepended by the loader (jaxfur/gl/_program.py): #version, the generated constants and
// feature #defines, then safe.glsl, tangents.glsl, hair.glsl, opacity.glsl, wetness.glsl.

struct FurParams {
    FUR_PARAMS_FIELDS  // the fields of jaxfur.FurParams (generated)
};

uniform FurParams dry;  // the parameters (or the dry set of a WetDry)
#ifdef WET_DRY
uniform FurParams wet;
uniform float fu;
#endif
uniform vec3 light_dir[N_LIGHTS_ARRAY];  // unit (set_lights)
uniform vec3 light_color[N_LIGHTS_ARRAY];

#ifndef FORWARD  // the forward pass (forward.frag) reads the surface, not a G-buffer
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
#ifdef WETNESS_MAP
uniform sampler2D gb_wetness;
#endif
#ifdef DRYING_MAP
uniform sampler2D gb_drying;
#endif
#if defined(MASK) && !defined(GBUFFER_PACKED)
uniform sampler2D gb_mask;
#endif
#ifdef CAST_SHADOW
uniform sampler2D gb_visibility;  // one light a channel
#endif
#endif  // FORWARD

out vec4 frag;

// Where each plane lives: separate textures (the default, from a NumPy G-buffer) or the
// packed render targets of the G-buffer pass (GBUFFER_PACKED: mask in normal.a, wetness
// in albedo.a, drying in tangent_map.a), or, in the forward pass (FORWARD), the
// rasterised surface itself: forward.frag defines these macros from the vertex attributes.
#ifndef FORWARD  // (in the forward pass forward.frag defines them all)
#define NORMAL_OF(ij) texelFetch(gb_normal, ij, 0).rgb
#define TANGENT_OF(ij) texelFetch(gb_tangent, ij, 0).rgb
#define VIEW_OF(ij) texelFetch(gb_view, ij, 0).rgb
#define ALBEDO_OF(ij) texelFetch(gb_albedo, ij, 0).rgb
#define SKIN_OF(ij) texelFetch(gb_skin, ij, 0).rgb
#define TANGENT_MAP_OF(ij) texelFetch(gb_tangent_map, ij, 0).rgb
#define VISIBILITY_OF(ij, i) texelFetch(gb_visibility, ij, 0)[i]  // GBuffer.visibility[i]
#ifdef GBUFFER_PACKED
#define MASK_OF(ij) texelFetch(gb_normal, ij, 0).a
#define WETNESS_OF(ij) texelFetch(gb_wetness, ij, 0).a
#define DRYING_OF(ij) texelFetch(gb_drying, ij, 0).a
#else
#define MASK_OF(ij) texelFetch(gb_mask, ij, 0).r
#define WETNESS_OF(ij) texelFetch(gb_wetness, ij, 0).r
#define DRYING_OF(ij) texelFetch(gb_drying, ij, 0).r
#endif
#endif

// WetDry.interpolate: the wetness function (3.20) on the fields WET_FIELDS (generated).
FurParams interpolate(float fu_) {
    FurParams P = dry;
#ifdef WET_DRY
#define LERP_FIELD(name) P.name = dry.name + fu_ * (wet.name - dry.name);
    WET_FIELDS(LERP_FIELD)
#undef LERP_FIELD
#endif
    return P;
}

void main() {
    ivec2 ij = ivec2(gl_FragCoord.xy);
#ifdef MASK
    if (MASK_OF(ij) < 0.5) { frag = vec4(0.0); return; }
#endif
    vec3 N, T, E;
    vec3 tm = vec3(0.0);
#ifdef TANGENT_MAP
    tm = TANGENT_MAP_OF(ij);
#endif
    hair_frame(NORMAL_OF(ij), TANGENT_OF(ij), VIEW_OF(ij), tm, N, T, E);
#ifdef WET_DRY
    float fu_local = fu;
#ifdef LOCAL_WETNESS
    float wetness_map = 0.0, drying_map = 0.0;
#ifdef WETNESS_MAP
    wetness_map = WETNESS_OF(ij);
#endif
#ifdef DRYING_MAP
    drying_map = DRYING_OF(ij);
#endif
    fu_local = local_wetness(fu, wetness_map, drying_map);  // SPEC 5.2
#endif
    FurParams P = interpolate(fu_local);  // (3.20)
#else
    FurParams P = dry;
#endif
    vec3 albedo = ALBEDO_OF(ij);
#ifdef SKIN
    vec3 psi_skin = SKIN_OF(ij) * P.Kdskin;  // (3.16)
#else
    vec3 psi_skin = albedo * P.Kdskin;
#endif
    vec3 cTE;
    float sin_TE = sin_between(T, E, cTE);
    float cos_TE = dot(T, E);
    float DA = P.D * A_h(P.l, P.rb, P.rt);
    float EN = dot(E, N);  // alpha_f(E)'s and the view terminator's (R36)
    float aE = alpha_f(sin_TE, EN, DA, P.ni);  // alpha_f(E)
#if defined(SPECULAR) && defined(SHIFT)
    vec3 Ts = specular_tangent(T, N, P.shift);  // the lobe's tilted tangent (R30)
    vec3 cTsE;
    float sin_TsE = sin_between(Ts, E, cTsE);
    float cos_TsE = dot(Ts, E);
#endif
    vec3 radiance = vec3(0.0);
    for (int i = 0; i < N_LIGHTS; ++i) {
        vec3 L = light_dir[i];  // unit: normalised once on the host (gl/_shade.py set_lights)
        vec3 cTL;
        float sin_TL = sin_between(T, L, cTL);
        float NL = dot(N, L);
        float aL = alpha_f(sin_TL, NL, DA, P.ni);  // alpha_f(L_i)
#if defined(DIRECTIONAL) || defined(LOBE_K)
        float K = K_dihedral(cTL, cTE, sin_TL, sin_TE);  // (3.4)
#endif
#ifdef DIRECTIONAL
        float fd = f_dir(K, P.rho_reflect, P.rho_transmit);
#else
        float fd = P.rho_reflect;  // K drops out of (3.5) when rho_reflect == rho_transmit
#endif
#if defined(SURFACE_SHADOW) && defined(VIEW_TERMINATOR)  // shifted with the view (R36)
        float fs = f_surface(terminator_cosine(NL, EN, P.wview), P.rho_surface, P.wmin, P.wmax);
#elif defined(SURFACE_SHADOW)
        float fs = f_surface(NL, P.rho_surface, P.wmin, P.wmax);
#else
        float fs = 1.0;
#endif
#ifdef SPECULAR
        float one_minus_base;
#ifdef SHIFT
        vec3 cTsL;
        float sin_TsL = sin_between(Ts, L, cTsL);
        float base = specular_base(dot(Ts, L), cos_TsE, sin_TsL, sin_TsE, one_minus_base);
#else
        float base = specular_base(dot(T, L), cos_TE, sin_TL, sin_TE, one_minus_base);
#endif
        float spec = psi_specular(P.Ks, P.p, base, one_minus_base);
#ifdef LOBE_K  // gathered toward back-scattering (R35)
        spec *= half_angle_power(K, P.qK);
#endif
#else
        float spec = 0.0;
#endif
#ifdef TINT
        float tint = P.tint;  // R29
#else
        float tint = 0.0;  // a white lobe
#endif
        vec3 hair = psi_hair(fd, fs, psi_diffuse(P.Kd, sin_TL), albedo, spec, tint);  // (3.8)
#ifdef SECOND_LOBE  // the second, white lobe of the unshifted tangent, outside f_dir (R32)
        float one_minus_base2;
        float base2 = specular_base(dot(T, L), cos_TE, sin_TL, sin_TE, one_minus_base2);
        float spec2 = psi_specular(P.Ks2, P.p2, base2, one_minus_base2);
#ifdef FACET  // weighted by how far its facet faces out of the coat (R34)
        spec2 *= half_angle_power(facet_cosine(L, E, T, N), P.q2);
#endif
        hair += vec3(fs * spec2);
#endif
#ifdef HAIR_SHADOW
        float w_hair = aE * (1.0 - P.s * aL);  // (3.18)
#else
        float w_hair = aE;
#endif
        float w_skin = (1.0 - aE) * (1.0 - aL);  // (3.17)
#ifdef CAST_SHADOW  // the cast shadow scales light i's whole term (docs/model.md)
        radiance += light_color[i] * (VISIBILITY_OF(ij, i) * (w_hair * hair + w_skin * psi_skin));
#else
        radiance += light_color[i] * (w_hair * hair + w_skin * psi_skin);  // (3.19)
#endif
    }
    frag = vec4(radiance, 1.0);
}
