// The fps floor of benchmarks/bench_preview.py --floor: the forward renderer's passes with
// no shading at all (a constant colour; `eye` only because the renderer sets it each frame).
uniform vec3 eye;
out vec4 frag;
void main() { frag = vec4(eye, 1.0); }
