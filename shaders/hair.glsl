// Light reflected by the reference hair (3.1-3.8): twin of jaxfur/model/_hair.py.

float psi_diffuse(float Kd, float sin_TL) { return Kd * sin_TL; }  // (3.1)

// The base of (3.2) and 1 - base = sin^2 / (1 + base) (see _hair.py); MIRROR selects the
// mirror-cone form (FurParams.specular).
float specular_base(float cos_TL, float cos_TE, float sin_TL, float sin_TE, out float one_minus_base) {
    float tt = cos_TL * cos_TE;
    float ss = sin_TL * sin_TE;
#ifdef MIRROR
    float base = ss - tt;  // LeBlanc's mirror cone
    float sine = sin_TL * cos_TE + cos_TL * sin_TE;
#else
    float base = tt + ss;  // (3.2) as written
    float sine = sin_TL * cos_TE - cos_TL * sin_TE;
#endif
    base = min(base, 1.0);
    one_minus_base = min(sine * sine / (1.0 + max(base, 0.0)), 1.0);
    return base;
}

float psi_specular(float Ks, float p, float base, float one_minus_base) {
    return Ks * safe_pow(base, one_minus_base, p);  // (3.2)
}

// n.N of the fibre's mirroring facet n = normalize(H - (H.T) T), H = normalize(L + E);
// N is the fallback of both normalisations (docs/model.md R34).
float facet_cosine(vec3 L, vec3 E, vec3 T, vec3 N) {
    vec3 H = normalize_or(L + E, N, EPS);
    vec3 n = normalize_or(H - dot(H, T) * T, N, EPS);
    return clamp(dot(n, N), -1.0, 1.0);
}

// ((1 + x)/2)^q of a cosine x: the facet factor (R34) and the back-scattering factor (R35).
float half_angle_power(float x, float q) {
    return safe_pow((1.0 + x) / 2.0, (1.0 - x) / 2.0, q);
}

// (3.4) from the cross products; 0 where T is parallel to L or E (sin product <= eps).
float K_dihedral(vec3 cTL, vec3 cTE, float sin_TL, float sin_TE) {
    float den = sin_TL * sin_TE;
    return clamp(safe_div(dot(cTL, cTE), den, den > EPS, 0.0), -1.0, 1.0);
}

float f_dir(float K, float rho_reflect, float rho_transmit) {
    return (1.0 + K) / 2.0 * rho_reflect + (1.0 - K) / 2.0 * rho_transmit;  // (3.5)
}

// The cosine the surface shadow reads, shifted with the view (R36): N.L + w (1 - N.E+).
float terminator_cosine(float NL, float NE, float w) { return NL + w * (1.0 - clamp(NE, 0.0, 1.0)); }

float f_surface(float NL, float rho_surface, float wmin, float wmax) {
    return 1.0 + rho_surface * (smoothstep37(NL, wmin, wmax) - 1.0);  // (3.6, 3.7)
}

// (3.8): the diffuse term takes the albedo's colour; the specular term is white, or
// (1 - tint) + tint albedo (docs/model.md R29; tint = 0 gives the white lobe exactly).
vec3 psi_hair(float f_dir_, float f_surface_, float psi_d, vec3 albedo, float psi_s, float tint) {
    return f_dir_ * f_surface_ * ((psi_d + psi_s * tint) * albedo + psi_s * (1.0 - tint));
}
