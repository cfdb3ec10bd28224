"""Build of jaxfur's optional native forward kernel (``jaxfur.model._native_ext``).

The metadata lives in pyproject.toml; this file only declares the C extension. It is
``optional=True``: without a working C compiler the install goes on with a warning and
``shade(..., kernel="native")`` runs the JAX kernel (``jaxfur.model.native_available()``
says which). The compiler's options are probed, best first:

- ``-O3 -fno-math-errno -fno-trapping-math -ffp-contract=off -fopenmp-simd``: vectorised
  across pixels, IEEE results op by op (no fused multiply-add, so every clone rounds alike;
  never ``-ffast-math``, which would let the compiler drop the guards' NaN/Inf handling);
- glibc's vector maths (libmvec) for exp/log/log1p/expm1, where it links;
- gcc ``target_clones`` of the kernel for AVX-512 and AVX2 with a portable default, chosen
  when the module loads (never ``-march=native``: a wheel may be copied to another CPU).

Constants shared with the Python model reach the C source as ``-D`` defines read from the
model's sources here (no import: the build environment has no JAX).
"""

import ast
import os
import shutil
import tempfile

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

HERE = os.path.dirname(os.path.abspath(__file__))
BASE_FLAGS = ["-O3", "-fno-math-errno", "-fno-trapping-math", "-ffp-contract=off"]

_PROBE = r"""
#include <math.h>
#ifdef JAXFUR_MVEC
#pragma omp declare simd notinbranch
extern float expf(float);
#pragma omp declare simd notinbranch
extern float log1pf(float);
#pragma omp declare simd notinbranch
extern float expm1f(float);
#pragma omp declare simd notinbranch
extern float logf(float);
#endif
CLONES void f(float *x, int n) {
#pragma omp simd
    for (int i = 0; i < n; i++) x[i] = expf(x[i]) + log1pf(x[i]) + expm1f(x[i]) + logf(x[i]);
}
int main(void) { float x[64] = {0}; f(x, 64); return (int)x[0] - 2; }
"""


def _constants() -> list[tuple[str, str]]:
    """The shared constants as ``-D`` defines, read from the model's Python sources."""

    def read(module: str, names: tuple[str, ...]) -> dict:
        path = os.path.join(HERE, "jaxfur", "model", module)
        with open(path) as f:
            tree = ast.parse(f.read())
        out = {}
        for node in tree.body:
            if isinstance(node, ast.Assign) and len(node.targets) == 1:
                t = node.targets[0]
                if isinstance(t, ast.Name) and t.id in names:
                    out[t.id] = ast.literal_eval(node.value)
        missing = set(names) - set(out)
        if missing:
            raise RuntimeError(f"setup.py: {sorted(missing)} not found in {path}")
        return out

    w = read("_wetness.py", ("TABLE_3_1_MAP_VALUES", "TABLE_3_1_LEVELS", "WETNESS_FLOOR"))
    o = read("_opacity.py", ("C_SATURATE",))
    t = read("_tangents.py", ("TANGENT_MAP_MIN_LENGTH",))

    def f32(x) -> str:
        return f"{float(x)!r}f"

    return [
        ("JAXFUR_TABLE_X", ",".join(f32(x) for x in w["TABLE_3_1_MAP_VALUES"])),
        ("JAXFUR_TABLE_Y", ",".join(f32(y) for y in w["TABLE_3_1_LEVELS"])),
        ("JAXFUR_WETNESS_FLOOR", f32(w["WETNESS_FLOOR"])),
        ("JAXFUR_C_SATURATE", f32(o["C_SATURATE"])),
        ("JAXFUR_TANGENT_MAP_MIN_LENGTH", f32(t["TANGENT_MAP_MIN_LENGTH"])),
    ]


class BuildNative(build_ext):
    """build_ext that picks the best option set the compiler accepts (see the docstring)."""

    def _works(self, flags: list[str], macros: list, libraries: list[str]) -> bool:
        tmp = tempfile.mkdtemp(prefix="jaxfur-probe-")
        try:
            src = os.path.join(tmp, "probe.c")
            with open(src, "w") as f:
                f.write(_PROBE)
            objs = self.compiler.compile([src], output_dir=tmp, extra_postargs=flags, macros=macros)
            self.compiler.link_executable(
                objs, "probe", output_dir=tmp, libraries=libraries, extra_postargs=flags
            )
            return True
        except Exception:  # a compile or link error: this option set is not available
            return False
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def build_extensions(self):
        clones = ("CLONES", '__attribute__((target_clones("avx512f","avx2","default")))')
        plain = ("CLONES", "")
        simd = ["-fopenmp-simd"]
        choices = [  # (flags, probe macros, libraries, defines for the kernel), best first
            (BASE_FLAGS + simd, [clones], ["mvec", "m"], ["JAXFUR_MVEC", "JAXFUR_CLONES"]),
            (BASE_FLAGS + simd, [clones], ["m"], ["JAXFUR_CLONES"]),
            (BASE_FLAGS + simd, [plain], ["mvec", "m"], ["JAXFUR_MVEC"]),
            (BASE_FLAGS + simd, [plain], ["m"], []),
            (BASE_FLAGS, [plain], ["m"], []),
        ]
        for flags, macros, libs, defines in choices:
            mvec = [("JAXFUR_MVEC", "1")] if "JAXFUR_MVEC" in defines else []
            if self._works(flags, macros + mvec, libs):
                break
        else:
            flags, libs, defines = [], ["m"], []
        print(f"jaxfur native kernel: flags {flags}, libraries {libs}, defines {defines}")
        for ext in self.extensions:
            ext.extra_compile_args = list(flags) + ["-pthread"]
            ext.extra_link_args = ["-pthread"]
            ext.libraries = list(libs)
            ext.define_macros = [(d, "1") for d in defines] + _constants()
        super().build_extensions()


setup(
    ext_modules=[
        Extension(
            "jaxfur.model._native_ext",
            sources=["csrc/jaxfur_native.c"],
            optional=True,
        )
    ],
    cmdclass={"build_ext": BuildNative},
)
