// Wetness and drying maps (SPEC 5.2, Table 3.1): twin of jaxfur/wetness.py.

// w(m) of Table 3.1 as a sum of clipped ramps; m is the map value in [0, 1].
float wetness_level(float m) {
    float m255 = 255.0 * m;
    return 1.0 - 0.25 * clamp(m255 / 100.0, 0.0, 1.0) - 0.25 * clamp((m255 - 100.0) / 50.0, 0.0, 1.0)
               - 0.25 * clamp((m255 - 150.0) / 50.0, 0.0, 1.0) - 0.25 * clamp((m255 - 200.0) / 55.0, 0.0, 1.0);
}

float ramp(float progress, float m) {
    return clamp(1.0 - (1.0 - progress) / max(wetness_level(m), 1e-6), 0.0, 1.0);
}

// wetness_or_drying_map is the wetness map, or (with DRYING) the drying map.
float local_wetness(float fu, float wetness_or_drying_map) {
#ifdef DRYING
    return 1.0 - ramp(1.0 - fu, wetness_or_drying_map);
#else
    return ramp(fu, wetness_or_drying_map);
#endif
}
