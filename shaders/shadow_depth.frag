// The shadow maps' pass: each fragment's window depth as seen from a light, into the R32F
// atlas (shadow.glsl reads it back exactly as written; jaxfur/gl/_shadow.py).
out vec4 frag;
void main() { frag = vec4(gl_FragCoord.z, 0.0, 0.0, 1.0); }
