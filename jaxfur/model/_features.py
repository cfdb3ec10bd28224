"""Which terms a scene uses, decided at trace time so unused work is never traced.

``Features`` is a frozen (hashable) dataclass passed to the jitted shader as a static
argument: each flag removes a term from the compiled program. ``Features.of`` derives it
from the inputs: structural flags from which G-buffer fields and how many lights exist,
value flags (``rho_surface == 0``, ``ni == inf``, ...) from parameter values *when they
are concrete*. Under a user's ``jit``/``grad``/``vmap`` the parameters are traced and
every value flag takes its general setting, so gradients are always complete.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._concrete import concrete
from ._params import WetDry


@dataclasses.dataclass(frozen=True)
class Features:
    """Which terms a shading program evaluates: static configuration, so what a scene does
    not need is left out of the traced program (``Features.of`` picks the smallest set that
    computes the same image; ``general()`` turns every term on).

    Arguments
    ---------
    n_lights
        How many lights the program loops over.
    tangent_map, local_wetness, drying, wetness_map, drying_map, wet_dry, skin, mask,
    cast_shadow
        Which inputs it reads (see the comments of each field).
    specular, tint, shift, lobe_k, second_lobe, facet, directional, surface_shadow,
    view_terminator, hair_shadow, finite_ni
        Which terms it evaluates; off only where the term is exactly neutral.
    convention
        The specular sign, ``"mirror"`` or ``"goldman"`` (``FurParams.specular``).
    """

    n_lights: int
    tangent_map: bool = False  # decode GBuffer.tangent_map (SPEC 4)
    local_wetness: bool = False  # per-pixel fu from a wetness/drying map (SPEC 5.2)
    drying: bool = False  # drive the drying map instead of the wetness map
    wetness_map: bool = False  # local_wetness reads GBuffer.wetness
    drying_map: bool = False  # local_wetness reads GBuffer.drying
    wet_dry: bool = False  # params is a WetDry: apply 3.20
    skin: bool = False  # separate skin colour (else the albedo)
    mask: bool = False  # zero the pixels outside GBuffer.mask
    cast_shadow: bool = False  # multiply light i's term by GBuffer.visibility[i]
    specular: bool = True  # some Ks != 0: evaluate (3.2)
    tint: bool = True  # some tint != 0 (and a specular term): colour the lobe (R29)
    shift: bool = True  # some shift != 0 (and a specular term): tilt the lobe's tangent (R30)
    lobe_k: bool = True  # some qK != 0 (and a specular term): the lobe's (1 + K)/2 power (R35)
    second_lobe: bool = True  # some Ks2 != 0: the second, white lobe (R32)
    facet: bool = True  # some q2 != 0 (and a second lobe): its facet factor (R34)
    directional: bool = True  # rho_reflect != rho_transmit somewhere: evaluate K (3.4)
    surface_shadow: bool = True  # rho_surface != 0: evaluate (3.6)
    # some wview != 0 (and a surface shadow): (3.6) at N.L shifted with the view (R36)
    view_terminator: bool = True
    hair_shadow: bool = True  # s != 0: hair-on-hair shadow of (3.18)
    finite_ni: bool = True  # some ni finite; False = Poisson limit everywhere
    convention: str = "mirror"  # sign of the specular lobe (FurParams.specular)

    @classmethod
    def of(cls, gbuffer, params, n_lights: int, drying: bool = False) -> Features:
        """The smallest program that computes the same image for these inputs."""
        sets = (params.dry, params.wet) if isinstance(params, WetDry) else (params,)
        wet_dry = isinstance(params, WetDry)
        has_w, has_d = gbuffer.wetness is not None, gbuffer.drying is not None
        drying = bool(drying) and wet_dry and (has_w or has_d)
        # the maps local_wetness reads: drying uses the drying map, else the inverted
        # wetness map (the default, SPEC 5.2); wetting uses the wetness map only
        read_d = drying and has_d
        read_w = wet_dry and has_w and not read_d

        def all_values(name, pred):
            # True only if the field is concrete in every set and pred holds everywhere.
            for p in sets:
                v = concrete(getattr(p, name))
                if v is None or not pred(v):
                    return False
            return True

        def differ(a, b):
            for p in sets:
                va, vb = concrete(getattr(p, a)), concrete(getattr(p, b))
                if va is None or vb is None or not np.array_equal(*np.broadcast_arrays(va, vb)):
                    return True
            return False

        specular = not all_values("Ks", lambda v: (v == 0).all())
        second_lobe = not all_values("Ks2", lambda v: (v == 0).all())
        surface_shadow = not all_values("rho_surface", lambda v: (v == 0).all())
        return cls(
            n_lights=n_lights,
            tangent_map=gbuffer.tangent_map is not None,
            local_wetness=read_w or read_d,
            drying=drying,
            wetness_map=read_w,
            drying_map=read_d,
            wet_dry=wet_dry,
            skin=gbuffer.skin is not None,
            mask=gbuffer.mask is not None,
            cast_shadow=gbuffer.visibility is not None,
            specular=specular,
            tint=specular and not all_values("tint", lambda v: (v == 0).all()),
            shift=specular and not all_values("shift", lambda v: (v == 0).all()),
            lobe_k=specular and not all_values("qK", lambda v: (v == 0).all()),
            second_lobe=second_lobe,
            facet=second_lobe and not all_values("q2", lambda v: (v == 0).all()),
            directional=differ("rho_reflect", "rho_transmit"),
            surface_shadow=surface_shadow,
            view_terminator=surface_shadow and not all_values("wview", lambda v: (v == 0).all()),
            hair_shadow=not all_values("s", lambda v: (v == 0).all()),
            finite_ni=not all_values("ni", lambda v: np.isinf(v).all()),
            convention=sets[0].specular,
        )

    def general(self) -> Features:
        """The same structure with every value-based term switched on (the general path)."""
        return dataclasses.replace(
            self,
            specular=True,
            tint=True,
            shift=True,
            lobe_k=True,
            second_lobe=True,
            facet=True,
            directional=True,
            surface_shadow=True,
            view_terminator=True,
            hair_shadow=True,
            finite_ni=True,
        )
