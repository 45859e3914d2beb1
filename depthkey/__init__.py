"""depthkey: depth keying for RGBD cine plates.

ToF depth from a monocular RGBD camera is registered to the RGB raster, upscaled with RGB
superpixels (Hach et al. 2016) and turned into hard depth keys, depth layers and deep EXRs.
The public API is declared here; the core never imports Blender's ``bpy``.
"""

__version__ = "0.1.0"

from .calib import Calibration, load_calibration
from .errors import (
    CalibrationError,
    ColorEncodingError,
    DepthKeyError,
    MissingDependencyError,
    OutputError,
    ParameterError,
    PlateError,
)
from . import frames
from .deep import DeepImage, read_deep, write_deep
from .key import finish_matte, key_depth
from .layers import DepthLayer, depth_layers, write_layers
from .pipeline import FrameResult, ProcessConfig, process_file, process_plate, process_sequence
from .plate import Plate, read_plate, write_plate, write_result
from .register import Registration, register_depth
from .superpixels import SUPERPIXEL_METHODS, segment
from .upscale import UPSCALE_METHODS, upscale
from .upscale.superpixel import PAPER as SUPERPIXEL_PAPER
from .upscale.superpixel import PREVIEW as SUPERPIXEL_PREVIEW
from .facets import facet_superpixels, flying_pixels
from . import temporal  # depthkey.temporal.pool_frames: the ToF pooled over frames

__all__ = [
    "__version__",
    "Calibration",
    "load_calibration",
    "DepthKeyError",
    "PlateError",
    "CalibrationError",
    "ColorEncodingError",
    "ParameterError",
    "MissingDependencyError",
    "OutputError",
    "key_depth",
    "finish_matte",
    "DepthLayer",
    "depth_layers",
    "write_layers",
    "DeepImage",
    "read_deep",
    "write_deep",
    "segment",
    "SUPERPIXEL_METHODS",
    "upscale",
    "UPSCALE_METHODS",
    "SUPERPIXEL_PAPER",
    "SUPERPIXEL_PREVIEW",
    "facet_superpixels",
    "flying_pixels",
    "Plate",
    "read_plate",
    "write_plate",
    "write_result",
    "Registration",
    "register_depth",
    "ProcessConfig",
    "FrameResult",
    "process_plate",
    "process_file",
    "process_sequence",
]
