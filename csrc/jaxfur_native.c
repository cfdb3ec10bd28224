/* jaxfur's native forward kernel: shade() of jaxfur/model (the Dry and Wet Fake Fur model,
 * thesis 3.1-3.2, docs/model.md) for float32 G-buffers and scalar parameters.
 *
 * The same equations, guards and evaluation order as the JAX one-pass kernel
 * (jaxfur/model/_one_pass.py, _hair.py, _opacity.py, _wetness.py, _tangents.py, _safe.py);
 * each function carries its JAX twin's name with a trailing underscore. Every guard is a
 * double select (the unsafe operand replaced before the operation, the result selected
 * after it), exactly as _safe.py: the build never uses -ffast-math, which would let the
 * compiler assume no NaN/Inf and drop them.
 *
 * Layout: pixels are processed in blocks of BLOCK; per block, stage 1 evaluates what every
 * light reads (frame, local parameters, view terms, alpha_f(E)) into block-local arrays,
 * stage 2 adds one light at a time into the three colour channels (the per-pixel tree once,
 * the per-channel tail after it: _one_pass.py), each stage a loop the compiler vectorises
 * across pixels (#pragma omp simd; glibc's libmvec for exp/log/log1p/expm1 when
 * JAXFUR_MVEC is defined; the tail of stage 2 specialised per combination of its terms),
 * the image written with streaming stores. With cast shadows (F_CAST_SHADOW) light i's
 * weights are multiplied by its visibility plane vis[i hw + p] before the channels, as
 * _one_pass.pixel_weights does (a shadowed light is computed too: NaN in, NaN out, as JAX).
 * The second, white lobe (F_SECOND_LOBE, docs/model.md R32: of the unshifted tangent T,
 * outside f_dir, untinted) joins the white specular weight b before that multiplication;
 * its Ks2 and p2 vary with wetness like Ks and p (R33: per pixel, second_params_), and with
 * F_FACET its power is weighted by the facet factor ((1 + n.N)/2)^q2 (R34: facet_weights).
 * With F_LOBE_K the first lobe's power is weighted by ((1 + K)/2)^qK (R35: lobe_k_weights).
 * With F_VIEW_TERMINATOR f_surface reads N.L + wview (1 - clamp(N.E, 0, 1)) (R36:
 * terminator_cosine_).
 * Rows of blocks are spread over POSIX threads; the GIL is released while they run. Kernel
 * clones for AVX-512 and AVX2 with a portable default are chosen at load time (gcc
 * target_clones) when JAXFUR_CLONES is defined.
 *
 * Constants shared with the Python model (Table 3.1, WETNESS_FLOOR, C_SATURATE,
 * TANGENT_MAP_MIN_LENGTH) come from jaxfur/model as generated -D defines (setup.py); the
 * fallbacks below are for a build by hand and are checked against Python by the tests
 * (jaxfur.model._native_ext.constants()).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <string.h>
#ifdef __SSE2__
#include <immintrin.h>
#endif

#ifdef JAXFUR_MVEC
/* glibc declares its vector variants only under __FAST_MATH__; declare them here so that
 * the vectoriser calls libmvec (_ZGV*_expf, ...) without fast-math's other assumptions. */
#pragma omp declare simd notinbranch
extern float expf(float);
#pragma omp declare simd notinbranch
extern float logf(float);
#pragma omp declare simd notinbranch
extern float log1pf(float);
#pragma omp declare simd notinbranch
extern float expm1f(float);
#endif

#ifndef JAXFUR_C_SATURATE
#define JAXFUR_C_SATURATE 40.0f
#endif
#ifndef JAXFUR_WETNESS_FLOOR
#define JAXFUR_WETNESS_FLOOR 1e-6f
#endif
#ifndef JAXFUR_TANGENT_MAP_MIN_LENGTH
#define JAXFUR_TANGENT_MAP_MIN_LENGTH 0.02f
#endif
#ifndef JAXFUR_TABLE_X /* Table 3.1: map values 0..255 and their wetness levels */
#define JAXFUR_TABLE_X 0.0f, 100.0f, 150.0f, 200.0f, 255.0f
#define JAXFUR_TABLE_Y 1.0f, 0.75f, 0.5f, 0.25f, 0.0f
#endif

#ifndef BLOCK
#define BLOCK 64 /* pixels a block: its scratch planes stay in L1 (9 % faster than 256 here) */
#endif

/* Feature flags (jaxfur.model.Features; bit order shared with _native.py). */
enum {
    F_TANGENT_MAP = 1 << 0,
    F_LOCAL_WETNESS = 1 << 1,
    F_DRYING = 1 << 2,
    F_WETNESS_MAP = 1 << 3,
    F_DRYING_MAP = 1 << 4,
    F_WET_DRY = 1 << 5,
    F_SKIN = 1 << 6,
    F_MASK = 1 << 7,
    F_SPECULAR = 1 << 8,
    F_TINT = 1 << 9,
    F_SHIFT = 1 << 10,
    F_DIRECTIONAL = 1 << 11,
    F_SURFACE = 1 << 12,
    F_HAIR_SHADOW = 1 << 13,
    F_FINITE_NI = 1 << 14,
    F_CAST_SHADOW = 1 << 15,
    F_SECOND_LOBE = 1 << 16,
    F_FACET = 1 << 17, /* the second lobe's facet factor (R34), only with F_SECOND_LOBE */
    F_LOBE_K = 1 << 18, /* the first lobe's back-scattering factor (R35), with F_SPECULAR */
    F_VIEW_TERMINATOR = 1 << 19, /* f_surface's cosine shifted with the view (R36), only
                                  * with F_SURFACE */
    F_GOLDMAN = 1 << 20, /* after the booleans: _native.py's _GOLDMAN_BIT */
};

/* FurParams fields in jaxfur.model.FIELDS order, then the wet values of WET_FIELDS
 * (l, rb, Kd, Ks, p, Kdskin, Ks2, p2, q2), then fu. */
enum { P_L, P_RB, P_RT, P_D, P_NI, P_KD, P_KS, P_P, P_RR, P_RTR, P_RS, P_WMIN, P_WMAX, P_S,
       P_KDSKIN, P_TINT, P_SHIFT, P_KS2, P_P2, P_Q2, P_QK, P_WVIEW, N_FIELDS };
/* (P_Q2, W_Q2: the second lobe's facet exponent, R34, F_FACET: facet_weights; per pixel
 * in Scratch.q2: second_params_. P_QK: the first lobe's back-scattering exponent, R35,
 * F_LOBE_K: lobe_k_weights; shared by dry and wet. P_WVIEW: the surface shadow's shift with
 * the view, R36, F_VIEW_TERMINATOR: terminator_cosine_; shared by dry and wet) */
/* (P_KS2, P_P2: the second, white lobe, R32, F_SECOND_LOBE: second_lobe, second_weights;
 * with their wet values W_KS2, W_P2 (R33) per pixel in Scratch.Ks2, p2: second_params_) */
enum { W_L = N_FIELDS, W_RB, W_KD, W_KS, W_P, W_KDSKIN, W_KS2, W_P2, W_Q2, P_FU, N_PARAMS };

static const float TABLE_X[5] = {JAXFUR_TABLE_X};
static const float TABLE_Y[5] = {JAXFUR_TABLE_Y};

typedef struct {
    const float *normal, *tangent, *view, *albedo, *skin, *tmap, *wet, *dry;
    const float *vis; /* (n_lights, hw): light i's cast-shadow visibility, or NULL */
    const uint8_t *mask;
    float *out;
    Py_ssize_t hw;
    int n_lights;
    const float *dirs, *colors; /* (n, 3) each; dirs unnormalised */
    float P[N_PARAMS];
    int flags;
} Job;

/* float32 thresholds of _safe.py: sqrt(tiny) = 2^-63, eps^2 = 2^-46, 1 - eps */
#define SQRT_TINY 1.0842021724855044e-19f
#define EPS2 1.4210854715202004e-14f
#define ONE_MINUS_EPS (1.0f - FLT_EPSILON)

#define CLONES
#ifdef JAXFUR_CLONES
#undef CLONES
#define CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#endif

#define INLINE static inline __attribute__((always_inline))

/* min/max as selects (minps/maxps; the inputs are never NaN here): libm's fminf/fmaxf have
 * NaN rules no vector instruction has, so gcc will not vectorise them without fast-math */
INLINE float min_(float a, float b) { return a < b ? a : b; }
INLINE float max_(float a, float b) { return a > b ? a : b; }
INLINE float clampf_(float x, float lo, float hi) { return min_(max_(x, lo), hi); }

/* `m ? a : b` for a condition the same for every pixel (a feature flag, a parameter test),
 * as a bitwise blend with the mask m = all ones or 0: gcc 12 does not vectorise a select of
 * per-pixel values on a loop-invariant condition. */
INLINE float usel_(uint32_t m, float a, float b) {
    uint32_t ua, ub, r;
    float f;
    memcpy(&ua, &a, 4), memcpy(&ub, &b, 4);
    r = (ua & m) | (ub & ~m);
    memcpy(&f, &r, 4);
    return f;
}
#define MASK(c) ((c) ? 0xFFFFFFFFu : 0u)

/* _safe.safe_sqrt with its default floor sqrt(tiny) */
INLINE float safe_sqrt_(float x) {
    int ok = x > SQRT_TINY;
    float r = sqrtf(ok ? x : 1.0f);
    return ok ? r : 0.0f;
}

/* _safe.smoothstep37 (3.7) for uniform a, b: ok_m = MASK(b - a > eps^2), width_1 = ok ?
 * b - a : 1 (computed once) */
INLINE float smoothstep37_(float x, float a, float width_1, uint32_t ok_m) {
    float t = clampf_(usel_(ok_m, (x - a) / width_1, 0.0f), 0.0f, 1.0f);
    t = usel_(ok_m, t, x > a ? 1.0f : 0.0f);
    return t * t * (3.0f - 2.0f * t);
}

/* _hair.terminator_cosine (R36): the cosine f_surface (3.6, 3.7) reads, N.L + w (1 -
 * clamp(N.E, 0, 1)), with NE stage_view's E.N (alpha_f(E)'s); vt_m = MASK(F_VIEW_TERMINATOR),
 * N.L itself without it (the thesis' shadow) */
INLINE float terminator_cosine_(float NL, float NE, float w, uint32_t vt_m) {
    return usel_(vt_m, NL + w * (1.0f - clampf_(NE, 0.0f, 1.0f)), NL);
}

/* _wetness.wetness_level: w(m) of Table 3.1, a sum of clipped ramps */
INLINE float wetness_level_(float m) {
    float m255 = 255.0f * m;
    float w = TABLE_Y[0];
    for (int i = 0; i < 4; i++) {
        float r = clampf_((m255 - TABLE_X[i]) / (TABLE_X[i + 1] - TABLE_X[i]), 0.0f, 1.0f);
        w = w + (TABLE_Y[i + 1] - TABLE_Y[i]) * r;
    }
    return w;
}

/* _wetness.map_wetness (SPEC 5.2) */
INLINE float map_wetness_(float fu, float m) {
    return clampf_(1.0f - (1.0f - fu) / max_(wetness_level_(m), JAXFUR_WETNESS_FLOOR), 0.0f,
                   1.0f);
}

/* Block-local planes: what every light reads. */
typedef struct {
    float N[3][BLOCK], T[3][BLOCK], cTE[3][BLOCK], Ts[3][BLOCK];
    float sin_TE[BLOCK], sin_TsE[BLOCK], cos_TsE[BLOCK], aE[BLOCK], DA[BLOCK];
    float cos_TE[BLOCK]; /* T.E with the sign of cos_TsE: the second lobe's, with a shift
                          * (stage_view writes it in its shifted specialisations) */
    float Kd[BLOCK], Ks[BLOCK], p[BLOCK], Kdskin[BLOCK], EN[BLOCK];
    float acc[3][BLOCK];
    /* one light's planes, and the operands of the transcendentals */
    float cTL[3][BLOCK], sin_TL[BLOCK], NL[BLOCK], aL[BLOCK], base[BLOCK], om[BLOCK];
    float pw[BLOCK], t1[BLOCK], t2[BLOCK], ok[BLOCK];
    float pw2[BLOCK], lg[BLOCK]; /* the second lobe's power (R32); pow_block_'s logarithm */
    float Ks2[BLOCK], p2[BLOCK]; /* the second lobe's local parameters (R33): second_params_ */
    float q2[BLOCK];             /* ... and its facet exponent (R34), with F_FACET */
    float E[3][BLOCK];           /* the unit view vector (stage_view; the facet's, R34) */
    float fw[BLOCK]; /* the local wetness (stage_view, written only with local wetness) */
} Scratch;

/* _opacity.alpha_f over a block: -expm1(ni log1p(-alpha_h)), alpha_h = D A_h sin(V,T) / V.N
 * (3.13-3.15), the logarithm and the exponential in loops of their own (a loop that calls
 * the vector maths once keeps few values live across the call, and the processor overlaps
 * the calls of consecutive vectors). `fin`: some ni finite (Features.finite_ni) and this ni
 * finite; a constant where inlined. */
INLINE void alpha_block_(Scratch *S, const float *sin_VT, const float *VN, float *out, int n,
                         float ni, float inv_ni, int finite_ni, const int fin) {
    const float limit = finite_ni ? min_(ni, JAXFUR_C_SATURATE) : JAXFUR_C_SATURATE;
    const float *DA = S->DA;
    float *c_ = S->t1, *okv = S->ok;
    int any_ok = 0;
#pragma omp simd reduction(| : any_ok)
    for (int j = 0; j < n; j++) {
        float num = DA[j] * sin_VT[j], vn = VN[j];
        /* _opacity.py's vn_ok & (num < limit where(vn_ok, VN, 0)): the same set, written
         * without a select of booleans (which gcc 12 does not vectorise) */
        int ok = (vn > SQRT_TINY) & (num < limit * vn);
        float c = ok ? num / (ok ? vn : 1.0f) : 0.0f; /* D A_h g (3.13, 3.14) */
        if (fin) c = -min_(c * inv_ni, ONE_MINUS_EPS); /* -alpha_h */
        c_[j] = c, okv[j] = ok ? 1.0f : 0.0f;
        any_ok |= ok;
    }
    if (!any_ok) { /* the whole block saturated (e.g. lit from behind): alpha_f = 1 */
        for (int j = 0; j < n; j++) out[j] = 1.0f;
        return;
    }
    if (fin) {
#pragma omp simd
        for (int j = 0; j < n; j++) c_[j] = -ni * log1pf(c_[j]); /* -ni log1p(-alpha_h) */
    }
#pragma omp simd
    for (int j = 0; j < n; j++) {
        float e = expm1f(-c_[j]);
        out[j] = okv[j] != 0.0f ? -e : 1.0f; /* (3.15) */
    }
}

/* _safe.safe_pow over a block: max(base, 0)^p with log1p(-(1 - base)) near 1; ok = base >
 * sqrt(tiny), near_one = base >= 1/2, written as float selects of one condition each (gcc
 * 12 does not vectorise selects of combined booleans). p: a plane, or NULL for the uniform
 * p1 (a constant where inlined); lg: NULL, or a plane that receives the logarithm each
 * power is exp(p lg) of, for a second power of the same base (pow_again_). Returns whether
 * some pixel of the block has a lobe (base > sqrt(tiny)); where none has, lg is not
 * written. */
INLINE int pow_block_(Scratch *S, const float *base, const float *sine2, const float *p,
                      float p1, float *out, float *lg, int n) {
    float *ls = S->t1, *ln = S->t2;
    int any_small = 0, any_near = 0; /* which logarithm some pixel of the block reads */
#pragma omp simd reduction(| : any_small, any_near)
    for (int j = 0; j < n; j++) {
        float b = base[j];
        float small = b < 0.5f ? b : 1.0f;
        small = b > SQRT_TINY ? small : 1.0f;
        ls[j] = small;
        any_small |= small != 1.0f;
        any_near |= b >= 0.5f;
    }
    /* A logarithm no pixel of the block selects is not evaluated (the same values: those
     * lanes are discarded by the selects below). Blocks are compact groups of pixels:
     * most lie wholly off the highlight (base < 1/2) or outside the lobe (base <= 0). */
    if (!any_small && !any_near) { /* no lobe anywhere in the block: 0 */
        memset(out, 0, sizeof(float) * (size_t)n);
        return 0;
    }
    if (any_small) {
#pragma omp simd
        for (int j = 0; j < n; j++) ls[j] = logf(ls[j]);
    }
    if (any_near) {
#pragma omp simd
        for (int j = 0; j < n; j++) {
            /* 1 - base = sin^2 / (1 + base) (specular_base), here where some pixel reads it */
            float b = base[j], om = min_(sine2[j] / (1.0f + max_(b, 0.0f)), 1.0f);
            ln[j] = log1pf(-(b >= 0.5f ? om : 0.0f));
        }
    }
    if (lg) { /* one loop each: a store on a condition would not vectorise */
#pragma omp simd
        for (int j = 0; j < n; j++) {
            float b = base[j], g = b >= 0.5f ? ln[j] : ls[j];
            float e = expf((p ? p[j] : p1) * g);
            out[j] = b > SQRT_TINY ? e : 0.0f;
            lg[j] = g;
        }
        return 1;
    }
#pragma omp simd
    for (int j = 0; j < n; j++) {
        float b = base[j], g = b >= 0.5f ? ln[j] : ls[j];
        float e = expf((p ? p[j] : p1) * g);
        out[j] = b > SQRT_TINY ? e : 0.0f;
    }
    return 1;
}

/* safe_pow of the base pow_block_ saw, at the exponent plane p, from the logarithm it wrote
 * into lg (`any`: its return value): the same values as pow_block_ of that base */
INLINE void pow_again_(const float *base, const float *lg, int any, const float *p, float *out,
                       int n) {
    if (!any) {
        memset(out, 0, sizeof(float) * (size_t)n);
        return;
    }
#pragma omp simd
    for (int j = 0; j < n; j++) {
        float e = expf(p[j] * lg[j]);
        out[j] = base[j] > SQRT_TINY ? e : 0.0f;
    }
}

/* Stage 1 of one block: hair_frame, local_params, view_terms, alpha_f(E). */
/* fin, tmap, shift, local: constants where inlined (one specialisation each, so that a
 * term a scene leaves out costs nothing) */
INLINE void stage_view(const Job *J, Scratch *S, Py_ssize_t i0, int n, const int fin,
                       const int tmap, const int shift, const int local) {
    const int fl = J->flags;
    const float *P = J->P;
    const Py_ssize_t hw = J->hw;
    const float *nx = J->normal + i0, *ny = nx + hw, *nz = ny + hw;
    const float *tx = J->tangent + i0, *ty = tx + hw, *tz = ty + hw;
    const float *vx = J->view + i0, *vy = vx + hw, *vz = vy + hw;
    const float *mx = J->tmap ? J->tmap + i0 : nx, *my = mx + hw, *mz = my + hw;
    const float *wm = J->wet ? J->wet + i0 : nx, *dm = J->dry ? J->dry + i0 : nx;
    const int wet_dry = (fl & F_WET_DRY) != 0;
    const int drying = (fl & F_DRYING) != 0, use_w = (fl & F_WETNESS_MAP) != 0;
    const int use_d = (fl & F_DRYING_MAP) != 0;
    /* which map local_wetness reads: 0 none (fu), 1 wetness, 2 drying, 3 1 - wetness */
    const int which = !local ? 0 : drying ? (use_d ? 2 : use_w ? 3 : 0) : (use_w ? 1 : 0);
    const int finite_ni = (fl & F_FINITE_NI) != 0;
    const float ni = P[P_NI], fu = P[P_FU];
    const float inv_ni = 1.0f / (isfinite(ni) ? ni : 1.0f);
    const float tm2 = JAXFUR_TANGENT_MAP_MIN_LENGTH * JAXFUR_TANGENT_MAP_MIN_LENGTH;
    const uint32_t wd_m = MASK(wet_dry), w1_m = MASK(which == 1), w2_m = MASK(which == 2);
    const uint32_t local_m = MASK(which);
    const float sg = (fl & F_GOLDMAN) ? 1.0f : -1.0f; /* cos_TsE's sign: stage_light */
#pragma omp simd
    for (int j = 0; j < n; j++) {
        /* hair_frame: N (fallback +Z), E (fallback N), T (tangent map, mesh tangent, N) */
        float a0 = nx[j], a1 = ny[j], a2 = nz[j];
        float n2 = a0 * a0 + a1 * a1 + a2 * a2;
        int ok = n2 > EPS2;
        float inv = ok ? 1.0f / sqrtf(ok ? n2 : 1.0f) : 0.0f;
        float N0 = ok ? a0 * inv : 0.0f, N1 = ok ? a1 * inv : 0.0f, N2 = ok ? a2 * inv : 1.0f;
        a0 = vx[j], a1 = vy[j], a2 = vz[j];
        n2 = a0 * a0 + a1 * a1 + a2 * a2;
        ok = n2 > EPS2;
        inv = ok ? 1.0f / sqrtf(ok ? n2 : 1.0f) : 0.0f;
        float E0 = ok ? a0 * inv : N0, E1 = ok ? a1 * inv : N1, E2 = ok ? a2 * inv : N2;
        float t0 = tx[j], t1 = ty[j], t2 = tz[j];
        if (tmap) { /* decode_tangent_map (SPEC 4) */
            a0 = 2.0f * mx[j] - 1.0f, a1 = 2.0f * my[j] - 1.0f, a2 = 2.0f * mz[j] - 1.0f;
            n2 = a0 * a0 + a1 * a1 + a2 * a2;
            ok = n2 > tm2;
            inv = ok ? 1.0f / sqrtf(ok ? n2 : 1.0f) : 0.0f;
            t0 = ok ? a0 * inv : t0, t1 = ok ? a1 * inv : t1, t2 = ok ? a2 * inv : t2;
        }
        n2 = t0 * t0 + t1 * t1 + t2 * t2;
        ok = n2 > EPS2;
        inv = ok ? 1.0f / sqrtf(ok ? n2 : 1.0f) : 0.0f;
        float T0 = ok ? t0 * inv : N0, T1 = ok ? t1 * inv : N1, T2 = ok ? t2 * inv : N2;
        /* local_params: (3.20) at fu, or at the local wetness of SPEC 5.2 */
        float f = fu;
        if (local) {
            float mw = wm[j], md = dm[j]; /* loaded always: a select, not a branch */
            float m = usel_(w1_m, mw, usel_(w2_m, md, 1.0f - mw));
            f = usel_(local_m, map_wetness_(fu, m), fu);
            S->fw[j] = f; /* for second_params_ (R33) */
        }
        float l = P[P_L], rb = P[P_RB], Kd = P[P_KD], Ks = P[P_KS], p = P[P_P];
        float Kdskin = P[P_KDSKIN];
        l = usel_(wd_m, l + f * (P[W_L] - l), l);
        rb = usel_(wd_m, rb + f * (P[W_RB] - rb), rb);
        Kd = usel_(wd_m, Kd + f * (P[W_KD] - Kd), Kd);
        Ks = usel_(wd_m, Ks + f * (P[W_KS] - Ks), Ks);
        p = usel_(wd_m, p + f * (P[W_P] - p), p);
        Kdskin = usel_(wd_m, Kdskin + f * (P[W_KDSKIN] - Kdskin), Kdskin);
        /* view_terms: sin(T,E) = |T x E|, the lobe's tangent T_s (R30) */
        float c0 = T1 * E2 - T2 * E1, c1 = T2 * E0 - T0 * E2, c2 = T0 * E1 - T1 * E0;
        float sin_TE = safe_sqrt_(c0 * c0 + c1 * c1 + c2 * c2);
        float S0 = T0, S1 = T1, S2 = T2, sin_TsE = sin_TE;
        if (shift) { /* specular_tangent: normalize(T + shift N), fallback T */
            float sh = P[P_SHIFT];
            a0 = T0 + sh * N0, a1 = T1 + sh * N1, a2 = T2 + sh * N2;
            n2 = a0 * a0 + a1 * a1 + a2 * a2;
            ok = n2 > EPS2;
            inv = ok ? 1.0f / sqrtf(ok ? n2 : 1.0f) : 0.0f;
            S0 = ok ? a0 * inv : T0, S1 = ok ? a1 * inv : T1, S2 = ok ? a2 * inv : T2;
            float d0 = S1 * E2 - S2 * E1, d1 = S2 * E0 - S0 * E2, d2 = S0 * E1 - S1 * E0;
            sin_TsE = safe_sqrt_(d0 * d0 + d1 * d1 + d2 * d2);
            /* the unshifted T.E, with cos_TsE's sign: the second lobe's (R32) */
            S->cos_TE[j] = sg * (T0 * E0 + T1 * E1 + T2 * E2);
        }
        float DA = P[P_D] * (l * (rb + P[P_RT]) / 2.0f); /* D A_h (3.9) */
        float EN = E0 * N0 + E1 * N1 + E2 * N2;
        S->EN[j] = EN;
        S->N[0][j] = N0, S->N[1][j] = N1, S->N[2][j] = N2;
        S->T[0][j] = T0, S->T[1][j] = T1, S->T[2][j] = T2;
        S->E[0][j] = E0, S->E[1][j] = E1, S->E[2][j] = E2;
        S->Ts[0][j] = S0, S->Ts[1][j] = S1, S->Ts[2][j] = S2;
        S->cTE[0][j] = c0, S->cTE[1][j] = c1, S->cTE[2][j] = c2;
        S->sin_TE[j] = sin_TE, S->sin_TsE[j] = sin_TsE;
        S->cos_TsE[j] = sg * (S0 * E0 + S1 * E1 + S2 * E2); /* exact: a sign */
        S->DA[j] = DA, S->Kd[j] = Kd, S->Ks[j] = Ks, S->p[j] = p, S->Kdskin[j] = Kdskin;
        S->acc[0][j] = 0.0f, S->acc[1][j] = 0.0f, S->acc[2][j] = 0.0f;
    }
    alpha_block_(S, S->sin_TE, S->EN, S->aE, n, ni, inv_ni, finite_ni, fin); /* alpha_f(E) */
}

/* local_params for the second lobe (R33): Ks2 and p2 of (3.20), as stage_view mixes Ks and
 * p, at its wetness (fu, or with local wetness the plane S->fw it wrote), into S->Ks2,
 * S->p2, once a block with F_SECOND_LOBE. A loop of its own, not one more term of
 * stage_view's specialisations: a scene without a second lobe runs them as before (one
 * store more with local wetness: no measurable cost; recomputing the local wetness here
 * instead cost 6 % of a second-lobe scene at 1024^2). local: a constant where inlined. */
INLINE void second_params_(const Job *J, Scratch *S, int n, const int local) {
    const float *P = J->P;
    const float fu = P[P_FU], ks2 = P[P_KS2], p2 = P[P_P2];
    const float ks2_w = P[W_KS2], p2_w = P[W_P2], q2 = P[P_Q2], q2_w = P[W_Q2];
    const uint32_t wd_m = MASK((J->flags & F_WET_DRY) != 0);
#pragma omp simd
    for (int j = 0; j < n; j++) {
        float f = local ? S->fw[j] : fu;
        S->Ks2[j] = usel_(wd_m, ks2 + f * (ks2_w - ks2), ks2);
        S->p2[j] = usel_(wd_m, p2 + f * (p2_w - p2), p2);
        S->q2[j] = usel_(wd_m, q2 + f * (q2_w - q2), q2); /* R34 (read with F_FACET only) */
    }
}

/* out *= safe_pow((1 + x)/2, (1 - x)/2, q) over a block, for a cosine x in [-1, 1] per
 * pixel (the half-angle factors of R34 and R35): the logarithm log1p(-(1 - x)/2) from
 * base 1/2 on, else log(base); 0 where base <= sqrt(tiny). q: a plane, or NULL for the
 * uniform q1. Uses S->t1, S->t2. */
INLINE void times_half_power_(Scratch *S, const float *x, const float *q, float q1, float *out,
                              int n) {
    float *b_ = S->t1, *g_ = S->t2;
#pragma omp simd
    for (int j = 0; j < n; j++) {
        float b = (1.0f + x[j]) / 2.0f, om = (1.0f - x[j]) / 2.0f;
        b_[j] = b;
        g_[j] = b >= 0.5f ? om : (b > SQRT_TINY ? b : 1.0f); /* the logarithm's operand */
    }
#pragma omp simd
    for (int j = 0; j < n; j++) {
        float b = b_[j], v = g_[j];
        float lg = b >= 0.5f ? log1pf(-v) : logf(v);
        float e = expf((q ? q[j] : q1) * lg);
        out[j] = out[j] * (b > SQRT_TINY ? e : 0.0f);
    }
}

/* The first lobe's back-scattering factor (R35) over a block, into its power S->pw: times
 * _hair.half_angle_power(K, qK) = ((1 + K)/2)^qK, K = K_dihedral of T (as light_tail_'s:
 * 0 where sin(T,L) sin(T,E) <= eps, clamped to [-1, 1]); K in S->om, free here. */
CLONES static void lobe_k_weights(const Job *J, Scratch *S, int n) {
    float *K_ = S->om;
#pragma omp simd
    for (int j = 0; j < n; j++) {
        float den = S->sin_TL[j] * S->sin_TE[j];
        float dk = S->cTL[0][j] * S->cTE[0][j] + S->cTL[1][j] * S->cTE[1][j] +
                   S->cTL[2][j] * S->cTE[2][j];
        int ok = den > FLT_EPSILON;
        K_[j] = clampf_(ok ? dk / (ok ? den : 1.0f) : 0.0f, -1.0f, 1.0f);
    }
    times_half_power_(S, K_, NULL, J->P[P_QK], S->pw, n);
}

/* The second lobe's facet factor (R34) over a block, into its power S->pw2: times
 * _hair.half_angle_power(facet_cosine(L, E, T, N), q2) = ((1 + c)/2)^q2, c = n.N of the
 * facet n = normalize(H - (H.T) T), H = normalize(L + E) (both normalisations falling back
 * to N); c in S->om, free here. */
CLONES static void facet_weights(Scratch *S, const float *L, int n) {
    const float L0 = L[0], L1 = L[1], L2 = L[2];
    float *c_ = S->om;
#pragma omp simd
    for (int j = 0; j < n; j++) {
        float N0 = S->N[0][j], N1 = S->N[1][j], N2 = S->N[2][j];
        float T0 = S->T[0][j], T1 = S->T[1][j], T2 = S->T[2][j];
        float h0 = L0 + S->E[0][j], h1 = L1 + S->E[1][j], h2 = L2 + S->E[2][j];
        float n2 = h0 * h0 + h1 * h1 + h2 * h2;
        int ok = n2 > EPS2;
        float inv = ok ? 1.0f / sqrtf(ok ? n2 : 1.0f) : 0.0f;
        h0 = ok ? h0 * inv : N0, h1 = ok ? h1 * inv : N1, h2 = ok ? h2 * inv : N2;
        float ht = h0 * T0 + h1 * T1 + h2 * T2;
        float f0 = h0 - ht * T0, f1 = h1 - ht * T1, f2 = h2 - ht * T2;
        n2 = f0 * f0 + f1 * f1 + f2 * f2;
        ok = n2 > EPS2;
        inv = ok ? 1.0f / sqrtf(ok ? n2 : 1.0f) : 0.0f;
        f0 = ok ? f0 * inv : N0, f1 = ok ? f1 * inv : N1, f2 = ok ? f2 * inv : N2;
        c_[j] = clampf_(f0 * N0 + f1 * N1 + f2 * N2, -1.0f, 1.0f);
    }
    times_half_power_(S, c_, S->q2, 0.0f, S->pw2, n);
}

/* channel_tail's sum for one light over a block (3.16, 3.19), from the weights a, b, c of
 * pixel_weights: with a skin colour, else psi_skin = Kdskin albedo in one plane d = a +
 * Kdskin c. With a cast shadow (`cast`, a constant where inlined) the weights are first
 * multiplied by the light's visibility V, as _one_pass.pixel_weights does: (V a, V b, V c),
 * or (V d, V b). */
INLINE void channel_sum_(const Job *J, Scratch *S, Py_ssize_t i0, int n, const float *I,
                         const float *a_, const float *b_, const float *c_, const float *V,
                         const int skin, const int cast) {
    const Py_ssize_t hw = J->hw;
    const float *ax = J->albedo + i0, *ay = ax + hw, *az = ay + hw;
    const float *kx = J->skin ? J->skin + i0 : ax, *ky = kx + hw, *kz = ky + hw;
    const float I0 = I[0], I1 = I[1], I2 = I[2];
#pragma omp simd
    for (int j = 0; j < n; j++) {
        float a = a_[j], b = b_[j], c = c_[j], k = S->Kdskin[j];
        float r0 = ax[j], r1 = ay[j], r2 = az[j], t0, t1, t2;
        if (skin) {
            if (cast) {
                float v = V[j];
                a = v * a, b = v * b, c = v * c;
            }
            t0 = a * r0 + b + c * (kx[j] * k);
            t1 = a * r1 + b + c * (ky[j] * k);
            t2 = a * r2 + b + c * (kz[j] * k);
        } else {
            float d = a + k * c;
            if (cast) {
                float v = V[j];
                d = v * d, b = v * b;
            }
            t0 = d * r0 + b, t1 = d * r1 + b, t2 = d * r2 + b;
        }
        S->acc[0][j] = S->acc[0][j] + I0 * t0;
        S->acc[1][j] = S->acc[1][j] + I1 * t1;
        S->acc[2][j] = S->acc[2][j] + I2 * t2;
    }
}

/* The second, white lobe's weight (R32), w_hair f_surface Ks2 lobe2 (no f_dir), added into
 * b = pb after light_tail_'s weights and their tint (the lobe is white: none of it joins
 * a), before the visibility and the channels; w_hair and f_surface evaluated as
 * light_tail_ does (the same values). A loop of its own, not one more specialisation of
 * light_tail_'s 48 (which doubled the build's time): without a second lobe nothing runs;
 * with one, this costs a pass over the block. surface, hair_shadow: constants where
 * inlined. */
INLINE void second_weights_(const Job *J, Scratch *S, float *pb, int n, const int surface,
                            const int hair_shadow) {
    const float *P = J->P;
    const float rs = P[P_RS], wmin = P[P_WMIN], wmax = P[P_WMAX], s = P[P_S];
    const float wv = P[P_WVIEW];
    const int width_ok = wmax - wmin > EPS2;
    const float width_1 = width_ok ? wmax - wmin : 1.0f;
    const uint32_t width_m = MASK(width_ok);
    const uint32_t vt_m = MASK((J->flags & F_VIEW_TERMINATOR) != 0); /* R36 */
#pragma omp simd
    for (int j = 0; j < n; j++) {
        float aE = S->aE[j], fs = 1.0f, w_hair = aE;
        if (surface) { /* f_surface (3.6) at the terminator's cosine (R36) */
            float x = terminator_cosine_(S->NL[j], S->EN[j], wv, vt_m);
            fs = 1.0f + rs * (smoothstep37_(x, wmin, width_1, width_m) - 1.0f);
        }
        if (hair_shadow) w_hair = aE * (1.0f - s * S->aL[j]); /* (3.18) */
        pb[j] = pb[j] + w_hair * fs * (S->Ks2[j] * S->pw2[j]); /* psi_specular2 = Ks2 lobe2 */
    }
}

CLONES static void second_weights(const Job *J, Scratch *S, float *pb, int n) {
    const int surface = (J->flags & F_SURFACE) != 0;
    const int hair_shadow = (J->flags & F_HAIR_SHADOW) != 0;
    switch (surface | hair_shadow << 1) {
    case 0: second_weights_(J, S, pb, n, 0, 0); break;
    case 1: second_weights_(J, S, pb, n, 1, 0); break;
    case 2: second_weights_(J, S, pb, n, 0, 1); break;
    default: second_weights_(J, S, pb, n, 1, 1); break;
    }
}

/* The second lobe's power over a block (R32): safe_pow of the unshifted T's base at the
 * local p2 (S->p2, R33).
 * `own`: its own base, from T.E (cos_TE with a shift, else cos_TsE, T's then) and the
 * light's T.L, sin(T,L) (a shift, or no first lobe); else the first lobe's base is T's and
 * its logarithm in lg (`any`: pow_block_'s return) gives the power. */
CLONES static void second_lobe(Scratch *S, const float *L, int n, int own, const float *cos_TE,
                               int any) {
    if (!own) {
        pow_again_(S->base, S->lg, any, S->p2, S->pw2, n);
        return;
    }
    const float L0 = L[0], L1 = L[1], L2 = L[2];
#pragma omp simd
    for (int j = 0; j < n; j++) { /* specular_base as stage_light's (the same values) */
        float T0 = S->T[0][j], T1 = S->T[1][j], T2 = S->T[2][j];
        float cos_TL = T0 * L0 + T1 * L1 + T2 * L2, cE = cos_TE[j];
        float sin_TL = S->sin_TL[j], sin_TE = S->sin_TE[j];
        float tt = cos_TL * cE, ss = sin_TL * sin_TE;
        float base = tt + ss;
        float sine = sin_TL * cE - cos_TL * sin_TE;
        S->base[j] = min_(base, 1.0f);
        S->om[j] = sine * sine;
    }
    pow_block_(S, S->base, S->om, S->p2, 0.0f, S->pw2, NULL, n);
}

/* The tail of stage_light: K_dihedral, f_dir, f_surface, psi_specular, the weights of
 * pixel_weights (3.16-3.19) and channel_tail's sum, as two loops (the per-pixel weights a,
 * b, c, then the channels: fewer values live at once). specular, tint, skin, surface,
 * directional, hair_shadow: constants where inlined, one specialisation per combination
 * (light_tail), so that a term a scene leaves out costs nothing; 7-9 % of the run time
 * at 1024^2 against selecting between both arms per pixel. V: the light's visibility over
 * the block (F_CAST_SHADOW), else NULL; one test a block and light chooses the sum's loop
 * (the sum without a cast shadow is the loop it was before it). */
INLINE void light_tail_(const Job *J, Scratch *S, Py_ssize_t i0, int n, const float *I,
                        const float *V, const int specular, const int tint, const int skin,
                        const int surface, const int directional, const int hair_shadow) {
    const float *P = J->P;
    const float rr = P[P_RR], rtr = P[P_RTR], rs = P[P_RS], wmin = P[P_WMIN];
    const float wmax = P[P_WMAX], s = P[P_S], tn = P[P_TINT], wv = P[P_WVIEW];
    const int width_ok = wmax - wmin > EPS2;
    const float width_1 = width_ok ? wmax - wmin : 1.0f;
    const uint32_t width_m = MASK(width_ok);
    const uint32_t vt_m = MASK((J->flags & F_VIEW_TERMINATOR) != 0); /* R36 */
    float *pa = S->t1, *pb = S->t2, *pc = S->ok; /* free here: the weights a, b, c */
#pragma omp simd
    for (int j = 0; j < n; j++) {
        float sin_TL = S->sin_TL[j], NL = S->NL[j], aE = S->aE[j], aL = S->aL[j];
        float fd = rr, fs = 1.0f, spec = 0.0f, w_hair = aE;
        if (directional) { /* K_dihedral (3.4), f_dir (3.5) */
            float den = sin_TL * S->sin_TE[j];
            float dk = S->cTL[0][j] * S->cTE[0][j] + S->cTL[1][j] * S->cTE[1][j] +
                       S->cTL[2][j] * S->cTE[2][j];
            int ok = den > FLT_EPSILON;
            float K = clampf_(ok ? dk / (ok ? den : 1.0f) : 0.0f, -1.0f, 1.0f);
            fd = (1.0f + K) / 2.0f * rr + (1.0f - K) / 2.0f * rtr;
        }
        if (surface) { /* f_surface (3.6) at the terminator's cosine (R36) */
            float x = terminator_cosine_(NL, S->EN[j], wv, vt_m);
            fs = 1.0f + rs * (smoothstep37_(x, wmin, width_1, width_m) - 1.0f);
        }
        if (specular) spec = S->Ks[j] * S->pw[j]; /* psi_specular (3.2) */
        if (hair_shadow) w_hair = aE * (1.0f - s * aL); /* (3.18) */
        float g = w_hair * (fd * fs);
        float a = g * (S->Kd[j] * sin_TL), b = g * spec, c = (1.0f - aE) * (1.0f - aL);
        if (tint) { /* R29 */
            float at = a + tn * b, bt = (1.0f - tn) * b;
            a = at, b = bt;
        }
        pa[j] = a, pb[j] = b, pc[j] = c;
    }
    if (J->flags & F_SECOND_LOBE) second_weights(J, S, pb, n); /* R32, into b */
    if (V)
        channel_sum_(J, S, i0, n, I, pa, pb, pc, V, skin, 1);
    else
        channel_sum_(J, S, i0, n, I, pa, pb, pc, V, skin, 0);
}

/* light_tail_ for key = specular | tint << 1 | skin << 2 | surface << 3 | directional << 4
 * | hair_shadow << 5 (tint only with specular: 48 keys) */
CLONES static void light_tail(const Job *J, Scratch *S, Py_ssize_t i0, int n, const float *I,
                              const float *V, int key) {
    switch (key) {
#define LT(k) \
    case k: \
        light_tail_(J, S, i0, n, I, V, (k) & 1, ((k) >> 1) & 1, ((k) >> 2) & 1, ((k) >> 3) & 1, \
                    ((k) >> 4) & 1, ((k) >> 5) & 1); \
        break;
#define LT4(k) LT(k) LT(k + 1) LT(k + 3) /* k + 2: tint without specular */
#define LT16(k) LT4(k) LT4(k + 4) LT4(k + 8) LT4(k + 12)
        LT16(0) LT16(16) LT16(32) LT16(48)
    }
}

/* Stage 2 of one block for one light (unit L, colour I, visibility V over the block or
 * NULL): light_factors, the planes of pixel_weights and channel_tail's sum (3.16-3.19),
 * in loops split around the transcendentals (alpha_block_, pow_block_; one loop before
 * them was 6 % slower: more values live at once). specular, fin, shift: constants where
 * inlined. The second lobe (R32, F_SECOND_LOBE): second_lobe, then second_weights in
 * light_tail_. */
INLINE void stage_light(const Job *J, Scratch *S, Py_ssize_t i0, int n, const float *L,
                        const float *I, const float *V, const int specular, const int fin,
                        const int shift) {
    const int fl = J->flags;
    const float *P = J->P;
    const Py_ssize_t hw = J->hw;
    const float *ax = J->albedo + i0, *ay = ax + hw, *az = ay + hw;
    const float *kx = J->skin ? J->skin + i0 : ax, *ky = kx + hw, *kz = ky + hw;
    const int tint = specular && (fl & F_TINT);
    const int hair_shadow = (fl & F_HAIR_SHADOW) != 0;
    const int finite_ni = (fl & F_FINITE_NI) != 0;
    const int skin = (fl & F_SKIN) != 0, directional = (fl & F_DIRECTIONAL) != 0;
    const int surface = (fl & F_SURFACE) != 0;
    const float ni = P[P_NI];
    const float inv_ni = 1.0f / (isfinite(ni) ? ni : 1.0f);
    const float L0 = L[0], L1 = L[1], L2 = L[2];
    /* sin(T,L) = |T x L|, N.L */
#pragma omp simd
    for (int j = 0; j < n; j++) {
        float N0 = S->N[0][j], N1 = S->N[1][j], N2 = S->N[2][j];
        float T0 = S->T[0][j], T1 = S->T[1][j], T2 = S->T[2][j];
        float c0 = T1 * L2 - T2 * L1, c1 = T2 * L0 - T0 * L2, c2 = T0 * L1 - T1 * L0;
        S->sin_TL[j] = safe_sqrt_(c0 * c0 + c1 * c1 + c2 * c2);
        S->NL[j] = N0 * L0 + N1 * L1 + N2 * L2;
        S->cTL[0][j] = c0, S->cTL[1][j] = c1, S->cTL[2][j] = c2;
    }
    alpha_block_(S, S->sin_TL, S->NL, S->aL, n, ni, inv_ni, finite_ni, fin); /* alpha_f(L) */
    const int second = (fl & F_SECOND_LOBE) != 0;
    if (specular) { /* specular_base (3.2); the lobe sees T_s (R30) */
#pragma omp simd
        for (int j = 0; j < n; j++) {
            float S0 = S->Ts[0][j], S1 = S->Ts[1][j], S2 = S->Ts[2][j];
            float sin_TsL = S->sin_TL[j];
            if (shift) {
                float d0 = S1 * L2 - S2 * L1, d1 = S2 * L0 - S0 * L2, d2 = S0 * L1 - S1 * L0;
                sin_TsL = safe_sqrt_(d0 * d0 + d1 * d1 + d2 * d2);
            }
            float cos_TL = S0 * L0 + S1 * L1 + S2 * L2, cos_TE = S->cos_TsE[j];
            float sin_TsE = S->sin_TsE[j];
            /* specular_base: cos_TE carries the convention's sign (stage_view), so tt + ss
             * is mirror's ss - tt or Goldman's tt + ss and sine is +-_hair.py's (only
             * sine^2 is read): the same bits as the two formulas, without a select of
             * both per pixel */
            float tt = cos_TL * cos_TE, ss = sin_TsL * sin_TsE;
            float base = tt + ss;
            float sine = sin_TsL * cos_TE - cos_TL * sin_TsE;
            base = min_(base, 1.0f);
            S->base[j] = base;
            S->om[j] = sine * sine; /* 1 - base from it in pow_block_, where it is read */
        }
    }
    int any = 0; /* some pixel of the block in T_s's lobe (pow_block_) */
    if (specular) /* safe_pow; without a shift a second lobe reuses its logarithm */
        any = pow_block_(S, S->base, S->om, S->p, 0.0f, S->pw, second && !shift ? S->lg : NULL,
                         n);
    if (specular && any && (fl & F_LOBE_K)) lobe_k_weights(J, S, n); /* R35 */
    if (second) /* R32: T's lobe (without a shift T_s = T: the first lobe's base serves) */
        second_lobe(S, L, n, shift || !specular, shift ? S->cos_TE : S->cos_TsE, any);
    if (second && (fl & F_FACET)) facet_weights(S, L, n); /* R34 */
    light_tail(J, S, i0, n, I, V,
               specular | tint << 1 | skin << 2 | surface << 3 | directional << 4 |
                   hair_shadow << 5);
}

/* One block of one output plane. Streaming stores where the plane is 16-byte aligned: the
 * image is written once and not read here, so its cache lines need not be read in first. */
INLINE void store_out_(float *dst, const float *src, int n) {
#ifdef __SSE2__
    if (((uintptr_t)dst & 15) == 0) {
        int j = 0;
        for (; j + 4 <= n; j += 4) _mm_stream_ps(dst + j, _mm_loadu_ps(src + j));
        for (; j < n; j++) dst[j] = src[j];
        return;
    }
#endif
    memcpy(dst, src, sizeof(float) * (size_t)n);
}

CLONES static void shade_range(const Job *J, const float *Lu, Py_ssize_t start, Py_ssize_t stop) {
    Scratch S;
    const Py_ssize_t hw = J->hw;
    const int masked = (J->flags & F_MASK) && J->mask;
    const int fl = J->flags, spec = (fl & F_SPECULAR) != 0;
    const int fin = (fl & F_FINITE_NI) && isfinite(J->P[P_NI]);
    const int shift = spec && (fl & F_SHIFT);
    const int local = (fl & F_WET_DRY) && (fl & F_LOCAL_WETNESS);
    const int vkey = fin | ((fl & F_TANGENT_MAP) ? 2 : 0) | (shift << 2) | (local << 3);
    const int lkey = spec | (fin << 1) | (shift << 2);
    const int second = (fl & F_SECOND_LOBE) != 0;
    const int cast = (fl & F_CAST_SHADOW) && J->vis;
    for (Py_ssize_t i0 = start; i0 < stop; i0 += BLOCK) {
        int n = (int)((stop - i0) < BLOCK ? (stop - i0) : BLOCK);
        float *o0 = J->out + i0, *o1 = o0 + hw, *o2 = o1 + hw;
        int any = !masked;
        if (masked) {
            for (int j = 0; j < n && !any; j++) any = J->mask[i0 + j] != 0;
        }
        if (!any || J->n_lights == 0) { /* all outside the mask (or no light): black */
            memset(o0, 0, n * sizeof(float)), memset(o1, 0, n * sizeof(float));
            memset(o2, 0, n * sizeof(float));
            continue;
        }
        switch (vkey) { /* one specialisation per combination of the costly terms */
#define SV(k) \
    case k: stage_view(J, &S, i0, n, (k) & 1, ((k) >> 1) & 1, ((k) >> 2) & 1, ((k) >> 3) & 1); \
        break;
#define SV4(k) SV(k) SV(k + 1) SV(k + 2) SV(k + 3)
            SV4(0) SV4(4) SV4(8) SV4(12)
        }
        if (second) { /* R33: the second lobe's Ks2, p2 per pixel */
            if (local)
                second_params_(J, &S, n, 1);
            else
                second_params_(J, &S, n, 0);
        }
        for (int k = 0; k < J->n_lights; k++) {
            const float *L = Lu + 3 * k, *I = J->colors + 3 * k;
            const float *V = cast ? J->vis + (Py_ssize_t)k * hw + i0 : NULL;
            switch (lkey) {
#define SL(k) \
    case k: stage_light(J, &S, i0, n, L, I, V, (k) & 1, ((k) >> 1) & 1, ((k) >> 2) & 1); break;
#define SL4(k) SL(k) SL(k + 1) SL(k + 2) SL(k + 3)
                SL4(0) SL4(4)
            }
        }
        if (masked) {
            const uint8_t *m = J->mask + i0;
#pragma omp simd
            for (int j = 0; j < n; j++) {
                S.acc[0][j] = m[j] ? S.acc[0][j] : 0.0f;
                S.acc[1][j] = m[j] ? S.acc[1][j] : 0.0f;
                S.acc[2][j] = m[j] ? S.acc[2][j] : 0.0f;
            }
        }
        store_out_(o0, S.acc[0], n), store_out_(o1, S.acc[1], n), store_out_(o2, S.acc[2], n);
    }
#ifdef __SSE2__
    _mm_sfence(); /* the streaming stores are weakly ordered: done before the thread ends */
#endif
}

typedef struct {
    const Job *J;
    const float *Lu;
    Py_ssize_t start, stop;
} Task;

static void *run_task(void *arg) {
    Task *t = (Task *)arg;
    shade_range(t->J, t->Lu, t->start, t->stop);
    return NULL;
}

#define MAX_THREADS 256

/* The light directions normalised once, as _safe.normalize(L, (0, 0, 1)) does per pixel. */
static void unit_lights(const float *dirs, int n, float *Lu) {
    for (int k = 0; k < n; k++) {
        float a0 = dirs[3 * k], a1 = dirs[3 * k + 1], a2 = dirs[3 * k + 2];
        float n2 = a0 * a0 + a1 * a1 + a2 * a2;
        int ok = n2 > EPS2;
        float inv = ok ? 1.0f / sqrtf(ok ? n2 : 1.0f) : 0.0f;
        Lu[3 * k] = ok ? a0 * inv : 0.0f;
        Lu[3 * k + 1] = ok ? a1 * inv : 0.0f;
        Lu[3 * k + 2] = ok ? a2 * inv : 1.0f;
    }
}

/* Returns 0, or an errno value if a thread could not be started (the rest then runs on the
 * calling thread: the image is complete either way). */
static int shade_threads(const Job *J, const float *Lu, int nthreads) {
    Py_ssize_t hw = J->hw;
    Py_ssize_t blocks = (hw + BLOCK - 1) / BLOCK;
    if (nthreads > MAX_THREADS) nthreads = MAX_THREADS;
    if (nthreads > blocks) nthreads = (int)blocks;
    if (nthreads < 1) nthreads = 1;
    Task tasks[MAX_THREADS];
    pthread_t ids[MAX_THREADS];
    int started[MAX_THREADS] = {0};
    for (int t = 0; t < nthreads; t++) {
        tasks[t].J = J, tasks[t].Lu = Lu;
        tasks[t].start = (blocks * t / nthreads) * BLOCK;
        tasks[t].stop = (blocks * (t + 1) / nthreads) * BLOCK;
        if (tasks[t].stop > hw) tasks[t].stop = hw;
    }
    int err = 0;
    for (int t = 1; t < nthreads; t++) {
        int e = pthread_create(&ids[t], NULL, run_task, &tasks[t]);
        started[t] = e == 0;
        if (e) err = e;
    }
    run_task(&tasks[0]);
    for (int t = 1; t < nthreads; t++) {
        if (started[t])
            pthread_join(ids[t], NULL);
        else
            run_task(&tasks[t]);
    }
    return err;
}

/* ---- Python binding ------------------------------------------------------------------ */

typedef struct {
    Py_buffer view;
    int held;
} Buf;

static void release_all(Buf *b, int n) {
    for (int i = 0; i < n; i++)
        if (b[i].held) PyBuffer_Release(&b[i].view), b[i].held = 0;
}

/* A C-contiguous buffer of `count` items of `itemsize` bytes (format 'f' for floats), or
 * None where `optional`. Sets a Python error and returns -1 on a mismatch. */
static int get_buf(PyObject *obj, Buf *b, const char *name, Py_ssize_t count, int itemsize,
                   int writable, int optional) {
    b->held = 0;
    if (obj == Py_None) {
        if (optional) return 0;
        PyErr_Format(PyExc_ValueError, "_native_ext.shade: %s is required", name);
        return -1;
    }
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) return -1;
    b->held = 1;
    const char *fmt = b->view.format ? b->view.format : "B";
    int fmt_ok = itemsize == 4 ? strcmp(fmt, "f") == 0 || strcmp(fmt, "<f") == 0 ||
                                     strcmp(fmt, "=f") == 0
                               : b->view.itemsize == 1;
    if (!fmt_ok || b->view.itemsize != itemsize || b->view.len != count * itemsize) {
        PyErr_Format(PyExc_ValueError,
                     "_native_ext.shade: %s must be a C-contiguous buffer of %zd %s, got "
                     "format %s, itemsize %zd, %zd bytes",
                     name, count, itemsize == 4 ? "float32" : "bytes", fmt,
                     b->view.itemsize, b->view.len);
        return -1;
    }
    return 0;
}

#define NBUF 14 /* the buffer arguments of shade(), out to params */

static PyObject *py_shade(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *objs[NBUF];
    Py_ssize_t hw;
    int n_lights, flags, nthreads;
    if (!PyArg_ParseTuple(args, "nOOOOOOOOOOOOOOiii", &hw, &objs[0], &objs[1], &objs[2],
                          &objs[3], &objs[4], &objs[5], &objs[6], &objs[7], &objs[8],
                          &objs[9], &objs[10], &objs[11], &objs[12], &objs[13], &n_lights,
                          &flags, &nthreads))
        return NULL;
    if (hw < 0 || n_lights < 0) {
        PyErr_SetString(PyExc_ValueError, "_native_ext.shade: hw and n_lights must be >= 0");
        return NULL;
    }
    /* params: the N_PARAMS (32) float32 values (FIELDS, the wet values of WET_FIELDS, fu) */
    static const char *names[NBUF] = {"out", "normal", "tangent", "view", "albedo", "skin",
                                      "tangent_map", "wetness", "drying", "visibility",
                                      "mask", "dirs", "colors", "params"};
    Py_ssize_t counts[NBUF] = {3 * hw, 3 * hw, 3 * hw, 3 * hw, 3 * hw, 3 * hw, 3 * hw, hw, hw,
                               (Py_ssize_t)n_lights * hw, hw, 3 * (Py_ssize_t)n_lights,
                               3 * (Py_ssize_t)n_lights, N_PARAMS};
    int sizes[NBUF] = {4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 1, 4, 4, 4};
    int optional[NBUF] = {0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 0, 0, 0};
    Buf b[NBUF];
    memset(b, 0, sizeof b);
    for (int i = 0; i < NBUF; i++) {
        if (get_buf(objs[i], &b[i], names[i], counts[i], sizes[i], i == 0, optional[i]) < 0) {
            release_all(b, NBUF);
            return NULL;
        }
    }
    Job J;
    memset(&J, 0, sizeof J);
#define PTR(i) (b[i].held ? b[i].view.buf : NULL)
    J.out = (float *)PTR(0);
    J.normal = PTR(1), J.tangent = PTR(2), J.view = PTR(3), J.albedo = PTR(4);
    J.skin = PTR(5), J.tmap = PTR(6), J.wet = PTR(7), J.dry = PTR(8), J.vis = PTR(9);
    J.mask = (const uint8_t *)PTR(10);
    J.dirs = PTR(11), J.colors = PTR(12);
#undef PTR
    memcpy(J.P, b[13].view.buf, sizeof J.P);
    J.hw = hw, J.n_lights = n_lights, J.flags = flags;
    if (((flags & F_SKIN) && !J.skin) || ((flags & F_TANGENT_MAP) && !J.tmap) ||
        ((flags & F_WETNESS_MAP) && !J.wet) || ((flags & F_DRYING_MAP) && !J.dry) ||
        ((flags & F_MASK) && !J.mask) || ((flags & F_CAST_SHADOW) && !J.vis)) {
        release_all(b, NBUF);
        PyErr_SetString(PyExc_ValueError, "_native_ext.shade: a flag names a missing plane");
        return NULL;
    }
    float *Lu = PyMem_Malloc(sizeof(float) * 3 * (size_t)(n_lights > 0 ? n_lights : 1));
    if (!Lu) {
        release_all(b, NBUF);
        return PyErr_NoMemory();
    }
    unit_lights(J.dirs, n_lights, Lu);
    int err;
    Py_BEGIN_ALLOW_THREADS err = shade_threads(&J, Lu, nthreads);
    Py_END_ALLOW_THREADS PyMem_Free(Lu);
    release_all(b, NBUF);
    return PyLong_FromLong(err);
}

static PyObject *py_info(PyObject *self, PyObject *noargs) {
    (void)self, (void)noargs;
    const char *isa = "default";
#ifdef JAXFUR_CLONES
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f"))
        isa = "avx512f";
    else if (__builtin_cpu_supports("avx2"))
        isa = "avx2";
#else
    isa = "portable (no clones)";
#endif
#ifdef JAXFUR_MVEC
    int mvec = 1;
#else
    int mvec = 0;
#endif
    return Py_BuildValue("{s:s,s:O,s:i}", "isa", isa, "libmvec", mvec ? Py_True : Py_False,
                         "block", BLOCK);
}

static PyObject *py_constants(PyObject *self, PyObject *noargs) {
    (void)self, (void)noargs;
    return Py_BuildValue("{s:d,s:d,s:d,s:(ddddd),s:(ddddd)}", "C_SATURATE",
                         (double)JAXFUR_C_SATURATE, "WETNESS_FLOOR",
                         (double)JAXFUR_WETNESS_FLOOR, "TANGENT_MAP_MIN_LENGTH",
                         (double)JAXFUR_TANGENT_MAP_MIN_LENGTH, "TABLE_X",
                         (double)TABLE_X[0], (double)TABLE_X[1], (double)TABLE_X[2],
                         (double)TABLE_X[3], (double)TABLE_X[4], "TABLE_Y", (double)TABLE_Y[0],
                         (double)TABLE_Y[1], (double)TABLE_Y[2], (double)TABLE_Y[3],
                         (double)TABLE_Y[4]);
}

static PyMethodDef methods[] = {
    {"shade", py_shade, METH_VARARGS,
     "shade(hw, out, normal, tangent, view, albedo, skin, tangent_map, wetness, drying, "
     "visibility, mask, dirs, colors, params, n_lights, flags, nthreads) -> 0 or the errno of "
     "a thread that could not start (its share then ran on the caller). Float32 planar "
     "buffers (visibility: n_lights planes of hw, light-major); see jaxfur/model/_native.py."},
    {"info", py_info, METH_NOARGS, "The kernel clone in use and whether libmvec is used."},
    {"constants", py_constants, METH_NOARGS, "The model constants compiled in."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "_native_ext",
                                       "jaxfur's native forward kernel (see _native.py).", -1,
                                       methods};

PyMODINIT_FUNC PyInit__native_ext(void) { return PyModule_Create(&moduledef); }
