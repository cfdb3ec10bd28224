"""The model: Dry and Wet Fake Fur, per pixel (docs/model.md).

Parameters (``FurParams``, ``WetDry``, the wetness function 3.20, presets), the per-pixel
inputs (``GBuffer``, ``Light``), the equations (hair 3.1-3.8, opacity 3.9-3.15, wetness
maps 5.2, tangents 4, the blend 3.16-3.19 in ``shade``), which terms a scene needs
(``Features``) and colour (sRGB, CIELAB). Imports nothing above it.
"""

from ._colour import lab_to_linear as lab_to_linear
from ._colour import linear_to_lab as linear_to_lab
from ._colour import srgb_decode as srgb_decode
from ._colour import srgb_encode as srgb_encode
from ._colour import srgb_to_lab as srgb_to_lab
from ._colour import to_uint8 as to_uint8
from ._features import Features as Features
from ._gbuffer import GBuffer as GBuffer
from ._gbuffer import Light as Light
from ._hair import K_dihedral as K_dihedral
from ._hair import f_dir as f_dir
from ._hair import f_surface as f_surface
from ._hair import psi_diffuse as psi_diffuse
from ._hair import psi_hair as psi_hair
from ._hair import psi_specular as psi_specular
from ._hair import specular_base as specular_base
from ._native import native_available as native_available
from ._opacity import A_h as A_h
from ._opacity import alpha_f as alpha_f
from ._opacity import opacity as opacity
from ._params import FIELDS as FIELDS
from ._params import WET_FIELDS as WET_FIELDS
from ._params import FurParams as FurParams
from ._params import WetDry as WetDry
from ._presets import PRESET_ALBEDO as PRESET_ALBEDO
from ._presets import PRESETS as PRESETS
from ._presets import preset as preset
from ._shading import shade as shade
from ._sharding import shard_rows as shard_rows
from ._tangents import comb_tangent as comb_tangent
from ._tangents import decode_tangent_map as decode_tangent_map
from ._tangents import hair_frame as hair_frame
from ._wetness import local_wetness as local_wetness
from ._wetness import wetness_level as wetness_level
