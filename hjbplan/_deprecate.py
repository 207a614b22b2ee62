"""Keyword renames of hjbplan 0.2, kept as deprecated aliases for one release.

>>> @renamed_keywords(method="iteration")
... def f(*, iteration="policy"):
...     return iteration
>>> import warnings
>>> with warnings.catch_warnings(record=True) as w:
...     warnings.simplefilter("always")
...     f(method="jacobi"), w[0].category.__name__
('jacobi', 'DeprecationWarning')
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable
from typing import Any


def renamed_keywords(**old_to_new: str | Callable[[Any], dict[str, Any]]):
    """Accept ``old=value`` for one release: warn, then pass it on as ``new=value``.

    A value in ``old_to_new`` is the new keyword's name, or a function of the old value that
    returns the new keywords (for a keyword split in two).
    """

    def deco(func):
        @functools.wraps(func)
        def wrapper(*args, **kwargs):
            for old, new in old_to_new.items():
                if old not in kwargs:
                    continue
                value = kwargs.pop(old)
                mapped = new(value) if callable(new) else {new: value}
                clash = sorted(k for k in mapped if k in kwargs)
                if clash:
                    raise TypeError(f"{func.__name__}() got both {old!r} (deprecated) and {clash[0]!r}")
                warnings.warn(
                    f"{func.__name__}({old}=...) is deprecated; use "
                    + ", ".join(f"{k}=..." for k in mapped) + " (the old name goes away in 0.3)",
                    DeprecationWarning, stacklevel=2)
                kwargs.update(mapped)
            return func(*args, **kwargs)

        return wrapper

    return deco
