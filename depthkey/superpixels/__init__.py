"""Superpixel segmentation of scene-linear RGB plates.

One generic entry point, :func:`segment`, dispatches over :data:`SUPERPIXEL_METHODS`
(colour-science style). Every method returns ``(H, W)`` int32 labels ``0..n-1`` in which
each label is one 4-connected region.

=========  ============================================================  ==============
method     algorithm                                                     module
=========  ============================================================  ==============
``slic``   Simple Linear Iterative Clustering (Achanta et al. 2012)      ``slic.py``
``seeds``  SEEDS (van den Bergh et al. 2012), OpenCV ximgproc            ``seeds.py``
``ers``    Entropy Rate Superpixels (Liu et al. 2011)                    ``ers.py``
``crs``    Contour-Relaxed Superpixels (Conrad et al. 2013)              ``crs.py``
=========  ============================================================  ==============

References
----------
T. Hach, J. Steurer, S. Knob, "High-Fidelity Time-of-Flight Edge Sampling Using
Superpixels", Electronic Imaging 2016 (Eqs. 1-5 describe the four candidates).
"""

from __future__ import annotations

import importlib

from depthkey._parallel import own_chunking
from depthkey.errors import MissingDependencyError, ParameterError

__all__ = ["segment", "SUPERPIXEL_METHODS"]

_DEFAULT_COMPACTNESS = {"slic": 10.0}


def _lazy(module: str, function: str):
    """Return a function that imports ``.module`` on first call and forwards to it."""

    def call(image, **kwargs):
        try:
            mod = importlib.import_module(f"{__name__}.{module}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{module}":
                raise
            raise MissingDependencyError(
                f"segment: method={module!r} is not available: module "
                f"depthkey.superpixels.{module} is not installed"
            ) from exc
        return getattr(mod, function)(image, **kwargs)

    call.__name__ = function
    call.__qualname__ = function
    call.__doc__ = f"Lazy forwarder to :func:`depthkey.superpixels.{module}.{function}`."
    return call


#: Method name -> segmentation function ``fn(image, *, n_segments, compactness, seed, ...)``.
SUPERPIXEL_METHODS = {
    "slic": _lazy("slic", "slic"),
    "seeds": _lazy("seeds", "seeds"),
    "ers": _lazy("ers", "ers"),
    "crs": _lazy("crs", "crs"),
}


@own_chunking
def segment(image, *, method: str = "slic", n_segments: int = 2000, compactness=None,
            seed: int = 0, **params):
    """Segment a scene-linear RGB image into superpixels.

    Parameters
    ----------
    image : (H, W, 3) float ndarray
        Scene-linear Rec.709 RGB (float32 preferred; any float dtype accepted). Colour
        distances are measured in CIE L*a*b* computed from it. Not modified.
    method : str, optional
        One of ``SUPERPIXEL_METHODS``: ``"slic"`` (default), ``"seeds"``, ``"ers"``,
        ``"crs"``.
    n_segments : int, optional
        Approximate number of superpixels, ``1 <= n_segments <= H * W``. Default 2000.
    compactness : float, optional
        Shape regularity (> 0), meaning method-specific (SLIC: ``m`` of Eq. 5, in L*a*b*
        units per grid interval). ``None`` uses the method's default. SEEDS has no
        compactness parameter (its shape term is ``prior``); a value given is validated
        and otherwise ignored.
    seed : int, optional
        Random seed, for methods with randomness; every method is deterministic for a
        given seed.
    **params
        Method-specific keyword parameters (e.g. ``max_num_iter`` for SLIC,
        ``num_levels``, ``prior``, ``histogram_bins``, ``iterations`` for SEEDS).

    Returns
    -------
    labels : (H, W) int32 ndarray
        Labels ``0..n-1``; each label is one 4-connected region.

    Raises
    ------
    ParameterError
        Unknown ``method`` (the message lists the valid names) or bad input.
    MissingDependencyError
        If the module implementing ``method`` is not installed.

    References
    ----------
    T. Hach, J. Steurer, S. Knob, "High-Fidelity Time-of-Flight Edge Sampling Using
    Superpixels", Electronic Imaging 2016, Eqs. 1-5.
    """
    if not isinstance(method, str) or method.lower() not in SUPERPIXEL_METHODS:
        raise ParameterError(
            f"segment: method must be one of {sorted(SUPERPIXEL_METHODS)}, got {method!r}"
        )
    name = method.lower()
    kwargs = dict(params)
    kwargs["n_segments"] = n_segments
    kwargs["seed"] = seed
    if compactness is None:
        if name in _DEFAULT_COMPACTNESS:
            kwargs["compactness"] = _DEFAULT_COMPACTNESS[name]
    else:
        kwargs["compactness"] = compactness
    return SUPERPIXEL_METHODS[name](image, **kwargs)
