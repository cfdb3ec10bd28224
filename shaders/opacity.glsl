// Opacity of the fur layer (3.9-3.15): twin of jaxfur/model/_opacity.py. C_SATURATE is a
// generated #define (the total coverage D A_h g beyond which alpha_f rounds to 1).

float A_h(float l, float rb, float rt) { return l * (rb + rt) / 2.0; }  // (3.9)

// 1 - (1 - alpha_h)^ni, alpha_h = D A_h sin(V,T) / (ni V.N); Poisson limit at ni = inf.
float alpha_f(float sin_VT, float VN, float DA, float ni) {
    float num = DA * sin_VT;
    bool vn_ok = VN > SQRT_TINY;
#ifdef FINITE_NI
    float limit = min(ni, C_SATURATE);
#else
    float limit = C_SATURATE;
#endif
    if (!vn_ok || !(num < limit * VN)) return 1.0;
    float c = num / VN;  // D A_h g                                             (3.13, 3.14)
#ifdef FINITE_NI
    if (!isinf(ni)) {
        float a = min(c * (1.0 / ni), 1.0 - EPS);  // alpha_h
        c = -ni * log1m(a);                        // -ni log1p(-alpha_h)
    }
#endif
    return one_minus_exp_neg(c);  // (3.15)
}
