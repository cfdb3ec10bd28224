"""A scene to an image on either backend (JAX or GLSL), supersampling, and parity."""

from ._render import SSAA_FACTORS as SSAA_FACTORS
from ._render import parity as parity
from ._render import placeholder_gbuffer as placeholder_gbuffer
from ._render import render_scene as render_scene
from ._render import scene_gbuffer as scene_gbuffer
