"""Lazy re-exports for the package ``__init__`` files (PEP 562 module ``__getattr__``).

``import lwcpl_cli`` must stay as cheap as ``lwcpl --help`` needs it to be: pinocchio, h5py,
scipy and pybullet load only when a name that needs them is first used.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_exports(package: str, exports: dict[str, str]) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package`` that import ``exports[name]`` (a module
    path relative to the package, such as ``.robots``) on first use of ``name``."""
    namespace = importlib.import_module(package).__dict__

    def __getattr__(name: str) -> object:
        try:
            module = exports[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module, package), name)
        namespace[name] = value  # the next look-up does not come here
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
