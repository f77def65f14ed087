"""torch and the network module, imported on first use.

Importing torch costs about 1.4 s here, and `soar list`, `soar run --dry-run` and `soar --help`
never touch a tensor. Modules on their import path write `from soar_core.lazy import torch` (and
`networks`) instead of `import torch`: the name is a module whose code runs the first time one
of its attributes is read (`importlib.util.LazyLoader`), and it is the module in `sys.modules`,
so torch is still imported once. Such modules read torch only inside functions (no default values that
read it at import time; `@no_grad` stands for the decorator `@torch.no_grad()`), and
`tests/test_cli.py` checks that these commands leave torch unloaded.
"""

from __future__ import annotations

import functools
import importlib.util
import sys
from collections.abc import Callable
from types import ModuleType
from typing import Any


def lazy_import(name: str) -> ModuleType:
    """`name` as a module that loads itself when first used (the loaded one if already there)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:
        raise ModuleNotFoundError(f"No module named '{name}'", name=name)
    spec.loader = importlib.util.LazyLoader(spec.loader)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def is_loaded(name: str) -> bool:
    """Whether `name` has been imported and run (a lazy module not yet used is not)."""
    module = sys.modules.get(name)
    return module is not None and not isinstance(module, importlib.util._LazyModule)


def no_grad(fn: Callable) -> Callable:
    """`@torch.no_grad()` for a module that reads torch lazily (the decorator itself would load
    it at import time)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with torch.no_grad():
            return fn(*args, **kwargs)

    return wrapper


torch = lazy_import("torch")
networks = lazy_import("soar_core.learn.networks")
