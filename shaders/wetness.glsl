// Wetness and drying maps (SPEC 5.2 rev. 2, Table 3.1): twin of jaxfur/model/_wetness.py.
// Table 3.1 (TABLE_3_1_SIZE, TABLE_3_1_MAP_VALUES, TABLE_3_1_LEVELS) and WETNESS_FLOOR are
// generated #defines (jaxfur/gl/_program.py); WETNESS_MAP / DRYING_MAP say which maps the
// program reads (Features.wetness_map / drying_map).

// w(m) of Table 3.1 as a sum of clipped ramps; m is the map value in [0, 1].
float wetness_level(float m) {
    float xs[TABLE_3_1_SIZE] = TABLE_3_1_MAP_VALUES;
    float ys[TABLE_3_1_SIZE] = TABLE_3_1_LEVELS;
    float m255 = 255.0 * m;
    float w = ys[0];
    // (the bound as `i < SIZE - 1`: Mesa unrolls this form; `i + 1 < SIZE` it kept a loop
    // and its local arrays on llvmpipe, a large share of the fragment time)
    for (int i = 0; i < TABLE_3_1_SIZE - 1; ++i)
        w += (ys[i + 1] - ys[i]) * clamp((m255 - xs[i]) / (xs[i + 1] - xs[i]), 0.0, 1.0);
    return w;
}

// SPEC 5.2's local wetness for one map: clamp(1 - (1 - fu) / max(w(m), eps), 0, 1).
float map_wetness(float fu, float m) {
    return clamp(1.0 - (1.0 - fu) / max(wetness_level(m), WETNESS_FLOOR), 0.0, 1.0);
}

// Per-pixel wetness; with DRYING the drying map, by default the inverted wetness map.
float local_wetness(float fu, float wetness_map, float drying_map) {
#ifdef DRYING
#if !defined(DRYING_MAP) && defined(WETNESS_MAP)
    drying_map = 1.0 - wetness_map;  // the default drying map
#endif
#if defined(DRYING_MAP) || defined(WETNESS_MAP)
    return map_wetness(fu, drying_map);  // read exactly like a wetness map (rev. 2)
#else
    return fu;
#endif
#else
#ifdef WETNESS_MAP
    return map_wetness(fu, wetness_map);
#else
    return fu;
#endif
#endif
}
