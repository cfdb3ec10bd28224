"""File input and output shared by every layer.

Input (``_input``): every file the tool reads, checked and named in one-line messages;
images opened lazily against a pixel limit; the files read are logged while
``recording_inputs`` is active. Typed key tables (``_keys``) for TOML/JSON. Output
(``_output``): paths checked before any work, never an input, atomic writes whose
temporary has the final suffix. Budgets (``_budget``): pixel limits, GL texture size,
memory. Errors (``_errors``): ``InputError`` (a ``ValueError``) and its subclasses
``OutputError`` and ``BudgetError``; the command line exits with code 2 on them. Cache
(``_cache``): arrays kept between runs in the folder ``caching`` chooses (the command line:
``user_cache()``); a broken entry is a miss.
"""

from ._budget import LLVMPIPE_MAX_TEXTURE as LLVMPIPE_MAX_TEXTURE
from ._budget import available_memory as available_memory
from ._budget import check_memory as check_memory
from ._budget import check_samples as check_samples
from ._budget import fit_bytes as fit_bytes
from ._budget import max_pixels_override as max_pixels_override
from ._budget import photo_limit as photo_limit
from ._budget import render_bytes as render_bytes
from ._budget import texture_limit as texture_limit
from ._cache import caching as caching
from ._cache import user_cache as user_cache
from ._errors import BudgetError as BudgetError
from ._errors import InputError as InputError
from ._errors import OutputError as OutputError
from ._input import InputLog as InputLog
from ._input import PixelLimit as PixelLimit
from ._input import check_input as check_input
from ._input import current_inputs as current_inputs
from ._input import image_size as image_size
from ._input import read_bytes as read_bytes
from ._input import read_image as read_image
from ._input import read_json as read_json
from ._input import read_mesh_bytes as read_mesh_bytes
from ._input import read_npy as read_npy
from ._input import read_text as read_text
from ._input import read_toml as read_toml
from ._input import recording_inputs as recording_inputs
from ._keys import Bool as Bool
from ._keys import Float as Float
from ._keys import Int as Int
from ._keys import Kind as Kind
from ._keys import ListOf as ListOf
from ._keys import OneOf as OneOf
from ._keys import Path as Path
from ._keys import Str as Str
from ._keys import Vec as Vec
from ._keys import check_table as check_table
from ._keys import check_value as check_value
from ._keys import show as show
from ._output import GIF_FORMATS as GIF_FORMATS
from ._output import IMAGE_FORMATS as IMAGE_FORMATS
from ._output import JSON_FORMATS as JSON_FORMATS
from ._output import NPY_FORMATS as NPY_FORMATS
from ._output import OutputFile as OutputFile
from ._output import OutputFolder as OutputFolder
from ._output import check_outputs as check_outputs
from ._output import on_create as on_create
from ._output import output_file as output_file
from ._output import output_folder as output_folder
from ._output import remove_stale as remove_stale
from ._output import write_atomic as write_atomic
from ._output import write_gif as write_gif
from ._output import write_image as write_image
from ._output import write_json as write_json
from ._output import write_npy as write_npy
from ._output import write_text as write_text
