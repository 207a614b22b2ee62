"""Connected regions of a boolean mask: the one labelling rule of the problem builders.

Regions are labelled with face connectivity (periodic axes ignored) and numbered 1, 2, ... in
raster (C) order of each component's first cell, i.e. the component touching the lowest row
first; 0 is "in no region". :mod:`.costs` (terminal costs per region) and :mod:`.boundary`
(boundary variants per region) both read regions through :func:`label_regions`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from ..world import as_mask

__all__ = ["label_regions"]


def label_regions(mask: ArrayLike) -> tuple[NDArray[np.int32], int]:
    """Connected components of a boolean mask (face connectivity, periodic axes ignored).

    Parameters
    ----------
    mask : array_like of bool, any shape

    Returns
    -------
    labels : int32 ndarray, the mask's shape
        0 off the mask, ``1..k`` on it, numbered in raster (C) order of each component's first cell.
    k : int
        Number of components.

    Examples
    --------
    >>> import numpy as np
    >>> m = np.array([[1, 0, 1], [1, 0, 0]], bool)
    >>> label_regions(m)[0]
    array([[1, 0, 2],
           [1, 0, 0]], dtype=int32)
    """
    labels, k = ndimage.label(as_mask("mask", mask))
    return labels.astype(np.int32), int(k)
