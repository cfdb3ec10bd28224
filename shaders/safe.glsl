// Guarded primitives: the twins of jaxfur/model/_safe.py (values only; GLSL has no
// gradients). Thresholds are the float32 ones the JAX code derives from its dtype: EPS
// (machine epsilon) and SQRT_TINY (sqrt of the smallest normal) are generated #defines
// (jaxfur/gl/_program.py). normalize_or is the twin of _safe.normalize (GLSL reserves the
// name); log1m and one_minus_exp_neg stand in for log1p and expm1, which GLSL lacks.

float safe_sqrt(float x) { return x > SQRT_TINY ? sqrt(x) : 0.0; }

float norm(vec3 v) { return safe_sqrt(dot(v, v)); }

// |A x B| (SPEC intro), accurate near parallel; the cross product comes back in c.
float sin_between(vec3 a, vec3 b, out vec3 c) {
    c = cross(a, b);
    return norm(c);
}

vec3 normalize_or(vec3 v, vec3 fallback, float min_length) {
    float n2 = dot(v, v);
    return n2 > min_length * min_length ? v * inversesqrt(n2) : fallback;
}

float safe_div(float num, float den, bool ok, float fallback) { return ok ? num / den : fallback; }

// max(base, 0)^p for p > 0 from 1 - base (no cancellation); exactly 0 below sqrt(tiny).
// log(base) is log1m(1 - base) from base >= 1/2 on; log1m's own branch (its series below
// 1/8, else log(1 - a)) is taken here so that one log serves both sides: llvmpipe evaluates
// both sides of every branch, and a second log was a measurable share of the fragment.
float log1m_series(float a);
float safe_pow(float base, float one_minus_base, float p) {
    if (!(base > SQRT_TINY)) return 0.0;
    bool near_one = base >= 0.5;
    float lg = log(near_one ? 1.0 - one_minus_base : base);
    return exp(p * (near_one && one_minus_base < 0.125 ? log1m_series(one_minus_base) : lg));
}

// (3.7) with the thesis' argument order (GLSL's smoothstep is reserved and differs).
float smoothstep37(float x, float a, float b) {
    float width = b - a;
    float t = width > EPS * EPS ? clamp((x - a) / width, 0.0, 1.0) : (x > a ? 1.0 : 0.0);
    return t * t * (3.0 - 2.0 * t);
}

// log1p(-a) for 0 <= a < 1 and -expm1(-c) for c >= 0, which GLSL lacks: short series where
// 1 - a or 1 - exp(-c) would cancel (truncation < 1.2e-10 and < 3e-10 relative).
float log1m_series(float a) {  // log1p(-a) for 0 <= a < 1/8
    float q = 1.0 / 9.0;
    q = 1.0 / 8.0 + a * q; q = 1.0 / 7.0 + a * q; q = 1.0 / 6.0 + a * q; q = 1.0 / 5.0 + a * q;
    q = 1.0 / 4.0 + a * q; q = 1.0 / 3.0 + a * q; q = 1.0 / 2.0 + a * q; q = 1.0 + a * q;
    return -a * q;
}

float log1m(float a) { return a < 0.125 ? log1m_series(a) : log(1.0 - a); }

float one_minus_exp_neg(float c) {
    if (c < 0.5) {
        float q = 1.0 / 362880.0;
        q = 1.0 / 40320.0 - c * q; q = 1.0 / 5040.0 - c * q; q = 1.0 / 720.0 - c * q;
        q = 1.0 / 120.0 - c * q; q = 1.0 / 24.0 - c * q; q = 1.0 / 6.0 - c * q;
        q = 1.0 / 2.0 - c * q; q = 1.0 - c * q;
        return c * q;
    }
    return 1.0 - exp(-c);
}
