"""Depth upscaling: registered low-res ToF depth -> depth on the RGB raster.

One entry point, :func:`upscale`, dispatches over :data:`UPSCALE_METHODS`
(colour-science style). The methods are the superpixel maximum-likelihood upscaler of
Hach et al. (2016) and the comparison upscalers of their Table 1, plus two modern
references:

==============  =============================================  ==================
name            method                                         module
==============  =============================================  ==================
``nearest``     nearest neighbour                              :mod:`.interp`
``bilinear``    bilinear                                       :mod:`.interp`
``bicubic``     bicubic (Keys, a = -0.5): the common base      :mod:`.interp`
``jbu``         joint bilateral upsampling (Kopf 2007)         :mod:`.filters`
``gf1``         guided filter, one stage (He 2010/2013)        :mod:`.filters`
``gf2``         guided filter, two stages                      :mod:`.filters`
``nafdu``       noise-aware filter (Chan 2008)                 :mod:`.filters`
``wmf``         weighted median filter (Min 2012, Zhang 2014)  :mod:`.filters`
``tgv``         anisotropic TGV-L2 (Ferstl 2013)               :mod:`.filters`
``sdis``        superpixel planes + MRF (Soh 2012)             :mod:`.filters`
``fgs``         fast global smoother (Min 2014)                :mod:`.filters`
``fbs``         fast bilateral solver (Barron & Poole 2016)    :mod:`.filters`
``superpixel``  superpixel ML depth (Hach et al. 2016)         :mod:`.superpixel`
==============  =============================================  ==================

Domain / range
--------------
=========  ==================  =========================================================
argument   shape               meaning
=========  ==================  =========================================================
rgb        (H, W, 3) float     scene-linear Rec.709 guide (finite)
depth      (h, w) float        registered ToF depth, metres, NaN = invalid; sample
                               (i, j) at RGB pixel coordinates ((j + 0.5) W / w,
                               (i + 0.5) H / h); W / w == H / h
return     (H, W) float32      depth, metres; NaN only where no valid sample lies within
                               ``hole_radius`` samples
=========  ==================  =========================================================
"""

from __future__ import annotations

import inspect

from depthkey._parallel import own_chunking
from depthkey.errors import ParameterError

from .filters import display_guide, fbs, fgs, gf1, gf2, jbu, nafdu, sdis, tgv, wmf
from .interp import bicubic, bilinear, nearest
from .superpixel import superpixel

__all__ = [
    "UPSCALE_METHODS",
    "upscale",
    "display_guide",
    "nearest",
    "bilinear",
    "bicubic",
    "jbu",
    "gf1",
    "gf2",
    "nafdu",
    "wmf",
    "tgv",
    "sdis",
    "fgs",
    "fbs",
    "superpixel",
]

#: Upscaling methods by name: ``name -> fn(rgb, depth, **params) -> (H, W) float32``.
UPSCALE_METHODS = {
    "nearest": nearest,
    "bilinear": bilinear,
    "bicubic": bicubic,
    "jbu": jbu,
    "gf1": gf1,
    "gf2": gf2,
    "nafdu": nafdu,
    "wmf": wmf,
    "tgv": tgv,
    "sdis": sdis,
    "fgs": fgs,
    "fbs": fbs,
    "superpixel": superpixel,
}


def _keywords(fn):
    return [
        p.name
        for p in inspect.signature(fn).parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    ]


@own_chunking
def upscale(rgb, depth, *, method="bicubic", **params):
    """Upscale registered low-res ToF depth to the RGB raster.

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear Rec.709 guide image.
    depth : ndarray, (h, w) float
        Registered ToF depth in metres, NaN = invalid, on a grid that is a plain rescale
        of the RGB raster (sample (i, j) at ((j + 0.5) W / w, (i + 0.5) H / h)).
    method : str, default "bicubic"
        A key of :data:`UPSCALE_METHODS`.
    **params
        Keyword parameters of the chosen method (see its docstring).

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres.

    Raises
    ------
    ParameterError
        Unknown ``method`` (the message lists the valid names), a parameter the method
        does not take, or bad input (see the method).

    References
    ----------
    Hach, T., Steurer, J., Knob, S. (2016). High-fidelity time-of-flight edge sampling
    using superpixels. IS&T Electronic Imaging, Table 1.

    Examples
    --------
    >>> import numpy as np
    >>> rgb = np.full((90, 160, 3), 0.18, np.float32)
    >>> depth = np.full((9, 16), 2.5, np.float32)
    >>> upscale(rgb, depth, method="jbu").shape
    (90, 160)
    """
    if not isinstance(method, str) or method not in UPSCALE_METHODS:
        raise ParameterError(
            f"method: expected one of {', '.join(map(repr, UPSCALE_METHODS))}, found {method!r}"
        )
    fn = UPSCALE_METHODS[method]
    accepted = _keywords(fn)
    unknown = sorted(set(params) - set(accepted))
    if unknown:
        raise ParameterError(
            f"params: method {method!r} takes {', '.join(accepted)}; found {', '.join(unknown)}"
        )
    return fn(rgb, depth, **params)
